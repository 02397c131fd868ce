"""Unsupervised audio labeler: noise / pour-in / pour-out from formant features, no ground truth.

The paper (§3.1, Fig. 3) labels each 50 ms window from its formants. We fit that labeling on a
dataset's own windows and name the clusters by physics, not by people:

1. noise is quiet. The energy histogram of the non-silent windows is split in two (Otsu); if the
   two sides are not clearly apart (`min_loud_gap_db`) the set holds no pouring at all, and fitting
   fails with a clear error rather than inventing classes.
2. the loud windows are clustered (diagonal Gaussian mixture on standardised spectral features,
   1..`max_loud_components` components chosen by BIC);
3. each loud cluster is named by what its lowest resonance does inside an episode: pouring into a
   cup shortens the air column, so f1 climbs (Spearman rank correlation of f1 with time within each
   episode, averaged over episodes); a stream on the table has no air column, so nothing climbs.
   Climbing clusters are pour-in, the others pour-out. A cluster too small to judge in any episode
   takes the name of the nearest judged one.
4. a fit that calls every window the same class is refused: it has found nothing to learn from.

Prediction needs no episode context (one window is enough), so the same fitted labeler labels a
simulated set, a converted phone video or live audio. It saves as plain JSON numbers, no pickle.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ucmr_policy.audio.formants import FORMANT_FEATURE_NAMES, SILENCE_DB
from ucmr_policy.constants import LABEL_NAMES, NOISE, POUR_IN, POUR_OUT

LABELER_VERSION = 1


class LabelerError(ValueError):
    """The features cannot support a labeling (too few windows, a single class, bad input)."""


@dataclass
class LabelerConfig:
    """Fit settings; defaults checked on all three simulated tasks (results/labeler_accuracy.json)."""

    cluster_features: tuple[str, ...] = ("centroid_hz",)
    max_loud_components: int = 3
    min_loud_gap_db: float = 10.0  # quiet and loud modes must be at least this far apart
    min_loud_windows: int = 10
    climb_threshold: float = 0.3  # mean Spearman(f1, time) of a pour-in cluster ...
    climb_min_z: float = 3.0  # ... and its evidence: combined z of the per-episode correlations
    min_windows_per_episode: int = 5  # an episode must show this many windows of a cluster to judge it
    seed: int = 0

    def __post_init__(self) -> None:
        self.cluster_features = tuple(self.cluster_features)
        unknown = [f for f in self.cluster_features if f not in FORMANT_FEATURE_NAMES]
        if unknown or not self.cluster_features:
            raise LabelerError(
                f"cluster_features must be a non-empty subset of {FORMANT_FEATURE_NAMES}, got {self.cluster_features}"
            )
        if self.max_loud_components < 1:
            raise LabelerError("max_loud_components must be >= 1")


def _transform(features: np.ndarray, names: tuple[str, ...], feature_names: tuple[str, ...]) -> np.ndarray:
    """Frequencies on a log scale (octaves), bandwidths in units of 100 Hz, energies in 10 dB."""
    cols = []
    for name in names:
        x = features[:, feature_names.index(name)].astype(np.float64)
        if name.startswith("f") or name == "centroid_hz":
            cols.append(np.log2(np.maximum(x, 50.0)))
        elif name.startswith("b"):
            cols.append(x / 100.0)
        else:
            cols.append(x / 10.0)
    return np.stack(cols, axis=1)


def _otsu(x: np.ndarray, bins: int = 256) -> float:
    hist, edges = np.histogram(x, bins=bins)
    centres = (edges[:-1] + edges[1:]) / 2
    w0 = np.cumsum(hist)
    w1 = w0[-1] - w0
    s0 = np.cumsum(hist * centres)
    m0 = s0 / np.maximum(w0, 1)
    m1 = (s0[-1] - s0) / np.maximum(w1, 1)
    between = w0 * w1 * (m0 - m1) ** 2
    return float(edges[int(np.argmax(between)) + 1])


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra = np.argsort(np.argsort(a)).astype(float)
    rb = np.argsort(np.argsort(b)).astype(float)
    ra -= ra.mean()
    rb -= rb.mean()
    denom = np.sqrt((ra * ra).sum() * (rb * rb).sum())
    return float((ra * rb).sum() / denom) if denom > 0 else 0.0


@dataclass
class AudioLabeler:
    """A fitted labeler: energy threshold + Gaussian mixture + a name per mixture component."""

    sample_rate: int
    energy_threshold_db: float
    cluster_features: tuple[str, ...]
    mean: list[float]  # standardisation of the transformed cluster features
    scale: list[float]
    weights: list[float]  # mixture, one entry per component
    means: list[list[float]]
    variances: list[list[float]]
    component_labels: list[int]
    feature_names: tuple[str, ...] = FORMANT_FEATURE_NAMES
    report: dict = field(default_factory=dict)
    version: int = LABELER_VERSION

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(
        cls,
        features: np.ndarray,
        episode_index: np.ndarray,
        frame_index: np.ndarray,
        sample_rate: int,
        config: LabelerConfig | None = None,
        feature_names: tuple[str, ...] = FORMANT_FEATURE_NAMES,
    ) -> AudioLabeler:
        """Fit on (N, F) formant features of whole episodes; no labels are used.

        The steps are those of the module docstring: split quiet from loud by energy, cluster the
        loud windows, name each cluster by whether its f1 climbs, and refuse a single-class result.
        """
        config = config or LabelerConfig()
        feature_names = tuple(feature_names)
        features = _check_features(features, feature_names)
        episode_index, frame_index = _check_window_indices(len(features), episode_index, frame_index)
        energy = features[:, feature_names.index("energy_db")]
        threshold, gap = _split_quiet_loud(energy, config)
        loud = energy > threshold
        x = _transform(features[loud], config.cluster_features, feature_names)
        mean, scale = x.mean(axis=0), x.std(axis=0) + 1e-6
        z = (x - mean) / scale
        mixture = _cluster_loud_windows(z, config)
        labeler = cls(
            sample_rate=int(sample_rate),
            energy_threshold_db=threshold,
            cluster_features=config.cluster_features,
            mean=mean.tolist(),
            scale=scale.tolist(),
            weights=mixture.weights_.tolist(),
            means=mixture.means_.tolist(),
            variances=mixture.covariances_.tolist(),
            component_labels=[POUR_OUT] * mixture.n_components,  # placeholder until named by climb below
            feature_names=feature_names,
        )
        evidence = _climb_evidence(
            features[loud, feature_names.index("f1")],
            episode_index[loud],
            frame_index[loud],
            labeler._components(z),
            mixture.n_components,
            config.min_windows_per_episode,
        )
        labeler.component_labels = _name_clusters_by_climb(evidence, mixture.means_, config)
        counts = np.bincount(labeler.predict(features), minlength=len(LABEL_NAMES))
        _refuse_single_class(counts)
        labeler.report = labeler._fit_report(
            n_windows=len(features),
            n_episodes=len(np.unique(episode_index)),
            loud_quiet_gap_db=gap,
            evidence=evidence,
            counts=counts,
            config=config,
        )
        return labeler

    def _fit_report(
        self,
        *,
        n_windows: int,
        n_episodes: int,
        loud_quiet_gap_db: float,
        evidence: list[ClimbEvidence],
        counts: np.ndarray,
        config: LabelerConfig,
    ) -> dict:
        """What the fit saw and decided, saved with the labeler so a dataset explains its labels."""
        centres = np.asarray(self.means) * np.asarray(self.scale) + np.asarray(self.mean)
        return {
            "n_windows": int(n_windows),
            "n_episodes": int(n_episodes),
            "energy_threshold_db": self.energy_threshold_db,
            "loud_quiet_gap_db": loud_quiet_gap_db,
            "components": [
                {
                    "weight": float(self.weights[k]),
                    "climb_score": evidence[k].score,
                    "climb_z": evidence[k].z,
                    "episodes_judged": evidence[k].episodes,
                    "label": LABEL_NAMES[self.component_labels[k]],
                    "mean_features": dict(zip(self.cluster_features, centres[k].tolist(), strict=True)),
                }
                for k in range(len(self.weights))
            ],
            "label_counts": {LABEL_NAMES[i]: int(c) for i, c in enumerate(counts)},
            "config": asdict(config),
        }

    # ------------------------------------------------------------------ prediction
    def _components(self, z: np.ndarray) -> np.ndarray:
        means, var = np.asarray(self.means), np.asarray(self.variances)
        log_p = (
            np.log(np.asarray(self.weights))[None, :]
            - 0.5 * np.sum(np.log(2 * np.pi * var), axis=1)[None, :]
            - 0.5 * np.sum((z[:, None, :] - means[None]) ** 2 / var[None], axis=2)
        )
        return np.argmax(log_p, axis=1)

    def predict(self, features: np.ndarray, sample_rate: int | None = None) -> np.ndarray:
        """Labels (N,) int64 for (N, F) formant features (computed at this labeler's sample rate)."""
        if sample_rate is not None and int(sample_rate) != self.sample_rate:
            raise LabelerError(
                f"wrong sample rate: this labeler was fitted on {self.sample_rate} Hz audio, got {sample_rate} Hz"
            )
        features = _check_features(features, self.feature_names)
        energy = features[:, self.feature_names.index("energy_db")]
        labels = np.full(len(features), NOISE, dtype=np.int64)
        loud = energy > self.energy_threshold_db
        if loud.any():
            x = _transform(features[loud], self.cluster_features, self.feature_names)
            z = (x - np.asarray(self.mean)) / np.asarray(self.scale)
            labels[loud] = np.asarray(self.component_labels, dtype=np.int64)[self._components(z)]
        return labels

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        d = asdict(self)
        d["cluster_features"] = list(self.cluster_features)
        d["feature_names"] = list(self.feature_names)
        d["label_names"] = list(LABEL_NAMES)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> AudioLabeler:
        if d.get("version") != LABELER_VERSION:
            raise LabelerError(f"unsupported labeler version {d.get('version')!r} (expected {LABELER_VERSION})")
        if list(d.get("label_names", LABEL_NAMES)) != list(LABEL_NAMES):
            raise LabelerError(f"labeler classes {d.get('label_names')} differ from {list(LABEL_NAMES)}")
        keys = {k: v for k, v in d.items() if k != "label_names"}
        keys["cluster_features"] = tuple(keys["cluster_features"])
        keys["feature_names"] = tuple(keys["feature_names"])
        return cls(**keys)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2))

    @classmethod
    def load(cls, path: str | Path) -> AudioLabeler:
        path = Path(path)
        if not path.exists():
            raise LabelerError(f"no labeler file at {path}")
        return cls.from_dict(json.loads(path.read_text()))


def _check_features(features: np.ndarray, feature_names: tuple[str, ...]) -> np.ndarray:
    features = np.asarray(features, dtype=np.float64)
    if features.ndim != 2 or features.shape[1] != len(feature_names):
        raise LabelerError(
            f"features must be (N, {len(feature_names)}) with columns {feature_names}, got shape {features.shape}"
        )
    if len(features) == 0:
        raise LabelerError("no windows to label")
    if not np.all(np.isfinite(features)):
        raise LabelerError("formant features contain NaN or inf")
    return features


def _check_window_indices(
    n_windows: int, episode_index: np.ndarray, frame_index: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    episode_index = np.asarray(episode_index).reshape(-1)
    frame_index = np.asarray(frame_index).reshape(-1)
    if not (len(episode_index) == len(frame_index) == n_windows):
        raise LabelerError(
            f"features ({n_windows}), episode_index ({len(episode_index)}) and "
            f"frame_index ({len(frame_index)}) must have one entry per window"
        )
    return episode_index, frame_index


def _split_quiet_loud(energy: np.ndarray, config: LabelerConfig) -> tuple[float, float]:
    """Step 1: the energy threshold (dB) above which a window is loud, and the loud-quiet median gap.

    Raises when the audible windows do not fall into two clearly separate energy modes: then the
    set holds no pouring, and any split would invent classes.
    """
    audible = energy > SILENCE_DB + 1e-3  # digital silence (a reset frame) is noise by definition
    if audible.sum() < 2 * config.min_loud_windows:
        raise LabelerError(f"too few audible windows to fit a labeler ({int(audible.sum())})")
    threshold = _otsu(energy[audible])
    quiet_e, loud_e = energy[audible & (energy <= threshold)], energy[energy > threshold]
    gap = float(np.median(loud_e) - np.median(quiet_e)) if len(loud_e) and len(quiet_e) else 0.0
    if len(loud_e) < config.min_loud_windows or gap < config.min_loud_gap_db:
        raise LabelerError(
            "single-class audio: every window sounds alike (no loud pouring windows stand out from "
            f"the background: {len(loud_e)} loud windows, median gap {gap:.1f} dB < "
            f"{config.min_loud_gap_db} dB), so the labeler cannot find noise / pour-in / pour-out. "
            "Fit it on a dataset that contains pours, then apply it with --labeler_path"
        )
    return threshold, gap


def _cluster_loud_windows(z: np.ndarray, config: LabelerConfig):
    """Step 2: the diagonal Gaussian mixture of the standardised loud windows with the lowest BIC."""
    from sklearn.mixture import GaussianMixture  # fit-time only; prediction is plain numpy

    best = None
    for k in range(1, min(config.max_loud_components, len(z) // config.min_loud_windows) + 1):
        gmm = GaussianMixture(k, covariance_type="diag", random_state=config.seed, n_init=2, reg_covar=1e-4).fit(z)
        bic = gmm.bic(z)
        if best is None or bic < best[0]:
            best = (bic, gmm)
    return best[1]


@dataclass(frozen=True)
class ClimbEvidence:
    """How consistently one cluster's f1 rises with time inside episodes (see `_climb_score`)."""

    score: float  # mean Spearman r of f1 with the frame index
    z: float  # the episodes' combined evidence
    episodes: int  # episodes with enough windows of the cluster to judge; 0: too small to judge


def _climb_evidence(
    f1: np.ndarray,
    episodes: np.ndarray,
    frames: np.ndarray,
    component: np.ndarray,
    n_components: int,
    min_windows: int,
) -> list[ClimbEvidence]:
    """Step 3a: the climb evidence of each mixture component, from its loud windows."""
    evidence = []
    for k in range(n_components):
        mine = component == k
        evidence.append(ClimbEvidence(*_climb_score(f1[mine], episodes[mine], frames[mine], min_windows)))
    return evidence


def _name_clusters_by_climb(
    evidence: list[ClimbEvidence], component_means: np.ndarray, config: LabelerConfig
) -> list[int]:
    """Step 3b: POUR_IN for a component whose f1 climbs, POUR_OUT otherwise.

    A component too small to judge takes the name of the nearest judged one (in standardised
    feature space); when no component can be judged the clusters cannot be named at all.
    """
    judged = [k for k, ev in enumerate(evidence) if ev.episodes > 0]
    if not judged:
        raise LabelerError(
            "cannot name the loud clusters: no episode has "
            f"{config.min_windows_per_episode} loud windows with a resonance"
        )
    names = []
    for k, ev in enumerate(evidence):
        if ev.episodes == 0:
            dist = [np.linalg.norm(np.subtract(component_means[k], component_means[j])) for j in judged]
            ev = evidence[judged[int(np.argmin(dist))]]
        climbs = ev.score >= config.climb_threshold and ev.z >= config.climb_min_z
        names.append(POUR_IN if climbs else POUR_OUT)
    return names


def _refuse_single_class(counts: np.ndarray) -> None:
    """Step 4: a labeling that puts every window in one class has found nothing to learn from."""
    if np.count_nonzero(counts) < 2:
        raise LabelerError(
            f"single-class label set: the fitted labeler calls every window '{LABEL_NAMES[int(np.argmax(counts))]}'"
        )


def _climb_score(
    f1: np.ndarray, episodes: np.ndarray, frames: np.ndarray, min_windows: int
) -> tuple[float, float, int]:
    """How consistently f1 rises with time inside episodes: (mean r, combined z, episodes judged).

    r is Spearman's rank correlation of f1 with the frame index per episode (windows with a formant,
    episodes with >= `min_windows` of them), averaged with window weights. z combines the episodes'
    evidence (Stouffer, r * sqrt(n - 1) per episode): a few windows of random f1 can correlate by
    chance, a climbing resonance over many windows cannot.
    """
    rs, ns = [], []
    for ep in np.unique(episodes):
        sel = (episodes == ep) & (f1 > 0)
        if sel.sum() < min_windows:
            continue
        rs.append(_spearman(frames[sel], f1[sel]))
        ns.append(int(sel.sum()))
    if not rs:
        return 0.0, 0.0, 0
    rs, ns = np.asarray(rs), np.asarray(ns)
    z = float(np.sum(rs * np.sqrt(ns - 1)) / np.sqrt(len(rs)))
    return float(np.average(rs, weights=ns)), z, len(rs)


def accuracy_table(pred: np.ndarray, truth: np.ndarray) -> dict:
    """Accuracy, per-class recall and the confusion matrix (rows truth, columns prediction)."""
    pred, truth = np.asarray(pred).reshape(-1), np.asarray(truth).reshape(-1)
    known = truth >= 0
    pred, truth = pred[known], truth[known]
    n = len(LABEL_NAMES)
    confusion = np.zeros((n, n), dtype=int)
    np.add.at(confusion, (truth, pred), 1)
    recall = {
        LABEL_NAMES[i]: (float(confusion[i, i] / confusion[i].sum()) if confusion[i].sum() else None) for i in range(n)
    }
    return {
        "accuracy": float((pred == truth).mean()) if len(truth) else None,
        "n_windows": int(len(truth)),
        "recall": recall,
        "confusion": confusion.tolist(),
        "labels": list(LABEL_NAMES),
    }
