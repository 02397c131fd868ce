"""Unsupervised audio labeler: noise / pour-in / pour-out from the physics of pouring, no ground truth.

The paper (§3.1, Fig. 3) labels each 50 ms window from its formants. A label that must hold on phone
recordings cannot lean on one synthesizer's spectrum or on absolute levels, so the labeler reads
what the physics guarantees, per recording (`resonance.py`): how far a window stands above the
recording's own noise floor, how much of its sound one third of an octave holds, and whether a
resonance ridge runs through it. It is fitted on a dataset's own windows:

1. noise is quiet: the levels above each recording's floor split in two (Otsu); if the two sides are
   not `min_loud_gap_db` apart the set holds no pouring, and fitting fails with a clear error
   rather than inventing classes.
2. how many kinds of loud sound: the share of the loud windows is modelled with one or two Gaussians
   (BIC, and two only if they are `min_kind_separation` apart, Ashman's D, and the smaller holds
   `min_kind_share` of the loud windows). A dataset with one kind of pour gets one kind.
3. each kind is named by what its resonance does inside an episode: pouring into a vessel shortens
   the air column, so the resonance climbs (`_name_kinds`); a stream on a table has no column, and
   nothing climbs. A climbing kind is pour-in, the other pour-out; two kinds must be one of each,
   else they are one kind.
4. labels: per recording, a Viterbi pass over the classes found, with diagonal Gaussian emissions
   (level, salience, share), a `switch_penalty` per change and no segment shorter than
   `min_segment_frames` (a recording shorter than that is one segment), so labels do not flicker.
5. a fit that calls every window the same class is refused: it has found nothing to learn from.

Gain, distance and a phone's automatic level cancel in step 1's floor, in the share and in the ridge
salience, so a labeler fitted on one recording chain applies to another. It saves as plain JSON.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ucmr_policy.audio.resonance import ResonanceConfig, ResonanceTrack, track_resonance
from ucmr_policy.constants import LABEL_NAMES, NOISE, POUR_IN, POUR_OUT

LABELER_VERSION = 3
EMISSION_FEATURES = ("level_db", "salience_db", "share_db")  # what each class's Gaussian is over
KIND_FEATURES = (1, 2)  # the columns that tell kinds of loud sound apart: ridge salience and share ...
FALLBACK_KIND_FEATURES = (2,)  # ... or the share alone, where that split is not physical (see `fit`)
QUIETEST_LEVEL_DB = 10.0  # features: levels below the recording's floor are clamped to -this
MIN_STDS = (0.5, 0.5, 0.5)  # no class model narrower than this in any feature
_LOG_2PI = float(np.log(2 * np.pi))


class LabelerError(ValueError):
    """The audio cannot support a labeling (too few windows, a single class, bad input)."""


@dataclass
class LabelerConfig:
    """Fit settings. Defaults chosen on a development water dataset, then frozen before scoring
    (results/labeler_robustness.json scores held-out episodes of every task)."""

    resonance: ResonanceConfig = field(default_factory=ResonanceConfig)
    min_loud_gap_db: float = 6.0  # quiet and loud modes must be at least this far apart
    max_quiet_db: float = 15.0  # and no window this far above its recording's floor is the room's ...
    min_loud_db: float = 10.0  # ... while the loud windows' median stands at least this far above it (else: the room)
    min_loud_windows: int = 10
    max_loud_kinds: int = 2
    min_kind_separation: float = 2.0  # Ashman's D between two share modes to call them two kinds
    min_kind_share: float = 0.05  # ... and the smaller must hold this share of the loud windows
    climb_threshold: float = 0.5  # mean Spearman(densest frequency, time) of a pour-in kind ...
    climb_min_z: float = 3.0  # ... and its evidence: combined z of the per-episode correlations
    ridge_climb_threshold: float = 0.25  # or the listener's ridge rises at least this steadily ...
    min_ridge_salience_db: float = 6.0  # ... and stands out this far (median over the kind's windows)
    min_windows_per_episode: int = 5  # an episode must show this many windows of a kind to judge it
    min_segment_frames: int = 3  # no label segment shorter than this (150 ms at 20 Hz)
    switch_penalty: float = 4.0  # nats per label change
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.resonance, dict):
            self.resonance = ResonanceConfig.from_dict(self.resonance)
        problems = list(self.resonance.problems())
        if self.max_loud_kinds not in (1, 2):
            problems.append(f"max_loud_kinds must be 1 or 2, got {self.max_loud_kinds}")
        if self.min_segment_frames < 1:
            problems.append(f"min_segment_frames must be >= 1, got {self.min_segment_frames}")
        if self.switch_penalty < 0:
            problems.append(f"switch_penalty must be >= 0, got {self.switch_penalty}")
        if not 0 < self.min_kind_share < 0.5:
            problems.append(f"min_kind_share must be in (0, 0.5), got {self.min_kind_share}")
        if problems:
            raise LabelerError("bad labeler config: " + "; ".join(problems))


@dataclass(frozen=True)
class WindowTracks:
    """`ResonanceTrack` numbers of many windows with their episode and frame, in the caller's order."""

    level_db: np.ndarray
    salience_db: np.ndarray
    share_db: np.ndarray
    ridge_hz: np.ndarray
    peak_hz: np.ndarray
    episode_index: np.ndarray
    frame_index: np.ndarray

    def features(self) -> np.ndarray:
        """(N, 3) float64: the `EMISSION_FEATURES` columns; a window far below the recording's floor
        (digital silence at a reset) counts as just below it, so it cannot stretch the noise model."""
        x = np.stack([getattr(self, f) for f in EMISSION_FEATURES], axis=1).astype(np.float64)
        x[:, 0] = np.maximum(x[:, 0], -QUIETEST_LEVEL_DB)
        return x

    def __len__(self) -> int:
        return len(self.level_db)

    @classmethod
    def concat(cls, parts: list[WindowTracks]) -> WindowTracks:
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in cls.__dataclass_fields__))

    def select(self, mask: np.ndarray) -> WindowTracks:
        return WindowTracks(*(getattr(self, f)[mask] for f in self.__dataclass_fields__))

    def episodes(self) -> list[np.ndarray]:
        """Positions of each episode's windows in frame order, episodes ascending (one sort for all:
        a scan per episode would cost episodes x windows, 2e10 steps at the paper's scale)."""
        order = np.lexsort((self.frame_index, self.episode_index))
        return np.split(order, np.flatnonzero(np.diff(self.episode_index[order])) + 1) if len(order) else []


def track_windows(
    audio: np.ndarray,
    episode_index: np.ndarray,
    frame_index: np.ndarray,
    sample_rate: int,
    config: ResonanceConfig | None = None,
) -> WindowTracks:
    """Track every episode of (N, samples) consecutive audio windows (any order) -> WindowTracks."""
    audio = np.asarray(audio)
    if audio.ndim != 2 or len(audio) == 0:
        raise LabelerError(f"audio must be (N, samples_per_window) with N >= 1, got shape {audio.shape}")
    if not np.all(np.isfinite(audio)):
        raise LabelerError("audio contains NaN or inf samples")
    episode_index, frame_index = _check_window_indices(len(audio), episode_index, frame_index)
    out = {f: np.zeros(len(audio), np.float32) for f in ResonanceTrack.__dataclass_fields__}
    skeleton = WindowTracks(**out, episode_index=episode_index, frame_index=frame_index)
    for where in skeleton.episodes():
        track = track_resonance(audio[where], sample_rate, config)
        for f in out:
            out[f][where] = getattr(track, f)
    return skeleton


@dataclass
class AudioLabeler:
    """A fitted labeler: per class found a diagonal Gaussian over `EMISSION_FEATURES`, the smoother."""

    sample_rate: int
    resonance: dict  # the ResonanceConfig the tracks must be computed with
    classes: list[int]  # label codes present (noise first)
    means: list[list[float]]  # per class in `classes`, per feature in EMISSION_FEATURES
    stds: list[list[float]]
    min_segment_frames: int
    switch_penalty: float
    report: dict = field(default_factory=dict)
    version: int = LABELER_VERSION

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(cls, tracks: WindowTracks, sample_rate: int, config: LabelerConfig | None = None) -> AudioLabeler:
        """Fit on the tracks of whole episodes (see the module docstring); no labels are used."""
        config = config or LabelerConfig()
        if len(tracks) == 0:
            raise LabelerError("no windows to label")
        x = tracks.features()
        # digital silence (a reset) far below the floor counts as just below it, as in `features`: else the
        # split falls between silence and the room, and the room's windows are called loud
        threshold, gap = _split_quiet_loud(x[:, 0], config)
        loud = tracks.level_db > threshold
        loud_tracks = tracks.select(loud)
        kinds = _loud_kinds(x[loud], config, KIND_FEATURES)
        names, evidence = _name_kinds(kinds, loud_tracks, config)
        if _out_stands_out(names, evidence):  # a stream on a table has no column to stand out: not that split
            kinds = _loud_kinds(x[loud], config, FALLBACK_KIND_FEATURES)
            names, evidence = _name_kinds(kinds, loud_tracks, config)
        if len(kinds) == 2 and sorted(names) != [POUR_IN, POUR_OUT]:  # not one of each: one kind
            kinds = [_Kind(1.0, np.ones(int(loud.sum()), bool))]
            names, evidence = _name_kinds(kinds, loud_tracks, config)
        members = [~loud] + [_expand(loud, k.member) for k in kinds]
        means, stds = [x[m].mean(axis=0) for m in members], [_std(x[m]) for m in members]
        for k in range(1, len(members)):  # every loud kind: the level of all loud windows
            means[k][0], stds[k][0] = x[loud, 0].mean(), _std(x[loud])[0]
        labeler = cls(
            sample_rate=int(sample_rate),
            resonance=config.resonance.to_dict(),
            classes=[NOISE, *names],
            means=[m.tolist() for m in means],
            stds=[s.tolist() for s in stds],
            min_segment_frames=config.min_segment_frames,
            switch_penalty=config.switch_penalty,
        )
        labels = labeler.predict(tracks)
        counts = np.bincount(labels, minlength=len(LABEL_NAMES))
        _refuse_single_class(counts)
        labeler.report = {
            "n_windows": len(tracks),
            "n_episodes": len(np.unique(tracks.episode_index)),
            "loud_threshold_db": threshold,
            "loud_quiet_gap_db": gap,
            "kinds_found": [LABEL_NAMES[n] for n in names],
            "kinds": [
                {"label": LABEL_NAMES[n], "share_of_loud": k.weight, **asdict(ev)}
                for n, k, ev in zip(names, kinds, evidence, strict=True)
            ],
            "label_counts": {LABEL_NAMES[i]: int(c) for i, c in enumerate(counts)},
            "config": asdict(config),
        }
        return labeler

    @classmethod
    def fit_audio(
        cls, audio, episode_index, frame_index, sample_rate: int, config: LabelerConfig | None = None
    ) -> AudioLabeler:
        """`fit` on raw (N, samples) windows."""
        config = config or LabelerConfig()
        return cls.fit(
            track_windows(audio, episode_index, frame_index, sample_rate, config.resonance), sample_rate, config
        )

    # ------------------------------------------------------------------ prediction
    def resonance_config(self) -> ResonanceConfig:
        return ResonanceConfig.from_dict(self.resonance)

    def log_emissions(self, tracks: WindowTracks) -> np.ndarray:
        """(N, classes) log-likelihood of each window's features under each class found."""
        x = tracks.features()[:, None, :]
        mean, std = np.asarray(self.means)[None], np.asarray(self.stds)[None]
        return np.sum(-0.5 * ((x - mean) / std) ** 2 - np.log(std) - 0.5 * _LOG_2PI, axis=2)

    def predict(self, tracks: WindowTracks) -> np.ndarray:
        """Labels (N,) int64, smoothed per episode (segments of >= min_segment_frames)."""
        emissions = self.log_emissions(tracks)
        codes = np.asarray(self.classes, dtype=np.int64)
        labels = np.empty(len(tracks), dtype=np.int64)
        for where in tracks.episodes():
            labels[where] = codes[segment_viterbi(emissions[where], self.min_segment_frames, self.switch_penalty)]
        return labels

    def label_audio(self, audio, episode_index, frame_index, sample_rate: int) -> np.ndarray:
        """Labels of raw (N, samples) windows recorded at this labeler's sample rate."""
        self.check_sample_rate(sample_rate)
        return self.predict(track_windows(audio, episode_index, frame_index, sample_rate, self.resonance_config()))

    def check_sample_rate(self, sample_rate: int) -> None:
        if int(sample_rate) != self.sample_rate:
            raise LabelerError(
                f"wrong sample rate: this labeler was fitted on {self.sample_rate} Hz audio, got {sample_rate} Hz"
            )

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        return {**asdict(self), "label_names": list(LABEL_NAMES)}

    @classmethod
    def from_dict(cls, d: dict) -> AudioLabeler:
        if d.get("version") != LABELER_VERSION:
            raise LabelerError(
                f"unsupported labeler version {d.get('version')!r} (expected {LABELER_VERSION}): "
                "refit it on the dataset (finalize without --labeler_path)"
            )
        if list(d.get("label_names", LABEL_NAMES)) != list(LABEL_NAMES):
            raise LabelerError(f"labeler classes {d.get('label_names')} differ from {list(LABEL_NAMES)}")
        return cls(**{k: v for k, v in d.items() if k != "label_names"})

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2))

    @classmethod
    def load(cls, path: str | Path) -> AudioLabeler:
        path = Path(path)
        if not path.exists():
            raise LabelerError(f"no labeler file at {path}")
        return cls.from_dict(json.loads(path.read_text()))


def segment_viterbi(log_emission: np.ndarray, min_segment: int, switch_penalty: float) -> np.ndarray:
    """Most likely class sequence (T,) for (T, K) log emissions, every segment >= `min_segment` long.

    Each class is a chain of `min_segment` states walked to its end before the class may change (the
    last state loops); a path starts at a chain's first state and ends at a chain's last, and each
    change costs `switch_penalty`. A sequence shorter than `min_segment` is one segment.
    """
    n, k = log_emission.shape
    m = int(min_segment)
    if n < m:
        return np.full(n, int(np.argmax(log_emission.sum(axis=0))))
    states = k * m  # state c * m + s: class c, s windows into its segment (capped at m - 1)
    move = np.full((states, states), -np.inf)  # move[from, to]
    for c in range(k):
        last = c * m + m - 1
        for s in range(1, m):
            move[c * m + s - 1, c * m + s] = 0.0
        move[last, last] = 0.0
        for d in range(k):
            if d != c:
                move[last, d * m] = -switch_penalty
    state_class = np.repeat(np.arange(k), m)
    score = np.where(np.arange(states) % m == 0, log_emission[0][state_class], -np.inf)
    came_from = np.zeros((n, states), dtype=np.int64)
    for t in range(1, n):
        candidates = score[:, None] + move
        came_from[t] = np.argmax(candidates, axis=0)
        score = candidates[came_from[t], np.arange(states)] + log_emission[t][state_class]
    state = int(np.argmax(np.where(np.arange(states) % m == m - 1, score, -np.inf)))
    labels = np.empty(n, dtype=np.int64)
    for t in range(n - 1, -1, -1):
        labels[t] = state_class[state]
        state = came_from[t, state]
    return labels


@dataclass(frozen=True)
class _Kind:
    weight: float  # share of the loud windows
    member: np.ndarray  # (loud windows,) bool


def _std(x: np.ndarray) -> np.ndarray:
    """Per-feature std, at least MIN_STDS (a class seen in few windows must not become a spike)."""
    return np.maximum(np.std(x, axis=0), MIN_STDS) if len(x) else np.ones(x.shape[1])


def _expand(mask: np.ndarray, member: np.ndarray) -> np.ndarray:
    out = np.zeros(len(mask), bool)
    out[np.flatnonzero(mask)[member]] = True
    return out


def _out_stands_out(names: list[int], evidence: list[ClimbEvidence]) -> bool:
    """A split whose pour-out kind's ridge stands out more than its pour-in kind's is not pour-in vs pour-out
    (on sand, the table hiss's sharp spectral edge reads as a salient "ridge"): `fit` splits by share alone."""
    if sorted(names) != [POUR_IN, POUR_OUT]:
        return False
    salience = {name: ev.ridge_salience_db for name, ev in zip(names, evidence, strict=True)}
    return salience[POUR_OUT] >= salience[POUR_IN]


def _loud_kinds(x: np.ndarray, config: LabelerConfig, features: tuple[int, ...]) -> list[_Kind]:
    """Step 2: one or two Gaussian kinds of loud window, by the `features` columns (`KIND_FEATURES`)."""
    from sklearn.mixture import GaussianMixture  # fit-time only; prediction is plain numpy

    z = x[:, features]
    whole = [_Kind(1.0, np.ones(len(z), bool))]
    if config.max_loud_kinds == 1 or len(z) < 2 * config.min_loud_windows:
        return whole
    one = GaussianMixture(1, covariance_type="diag", random_state=config.seed).fit(z)
    two = GaussianMixture(2, covariance_type="diag", random_state=config.seed, n_init=3).fit(z)
    mu, var, w = two.means_, two.covariances_, two.weights_
    separation = float(np.sqrt(np.sum(2 * (mu[0] - mu[1]) ** 2 / (var[0] + var[1]))))
    if two.bic(z) >= one.bic(z) or separation < config.min_kind_separation or w.min() < config.min_kind_share:
        return whole
    member = two.predict(z)
    return [_Kind(float(w[i]), member == i) for i in range(2)]


@dataclass(frozen=True)
class ClimbEvidence:
    """How consistently a kind's resonance rises with time inside episodes (see `_climb_score`)."""

    climb_score: float  # mean Spearman r with the frame index of where the sound is densest ...
    climb_z: float  # ... and the episodes' combined evidence
    ridge_climb_score: float  # the same for the tracked ridge ...
    ridge_climb_z: float
    ridge_salience_db: float  # ... which counts only if the ridge stands out (median salience)
    episodes_judged: int  # episodes with enough windows of the kind to judge

    def climbs(self, config: LabelerConfig) -> bool:
        densest = self.climb_score >= config.climb_threshold and self.climb_z >= config.climb_min_z
        ridge = self.ridge_climb_score >= config.ridge_climb_threshold and self.ridge_climb_z >= config.climb_min_z
        return densest or (ridge and self.ridge_salience_db >= config.min_ridge_salience_db)

    @property
    def score(self) -> float:
        return max(self.climb_score, self.ridge_climb_score)


def _name_kinds(kinds: list[_Kind], loud: WindowTracks, config: LabelerConfig):
    """Step 3: POUR_IN for a kind whose resonance climbs steadily, POUR_OUT otherwise.

    A resonance climbs if the frequency where each window's sound is densest rises within episodes,
    or, when splash hides it there, if the tracked ridge rises and stands out (median salience >=
    `min_ridge_salience_db`: a ridge kept continuous through a featureless splash can drift upwards,
    but it does not stand out). Two kinds that both climb are one kind split in two (a stream on a
    table has no column to climb), and `fit` merges them.
    """
    evidence = []
    for kind in kinds:
        mine = loud.select(kind.member)
        densest = _climb_score(mine, mine.peak_hz, config.min_windows_per_episode)
        ridge = _climb_score(mine, mine.ridge_hz, config.min_windows_per_episode)
        salience = float(np.median(mine.salience_db)) if len(mine) else 0.0
        evidence.append(ClimbEvidence(densest[0], densest[1], ridge[0], ridge[1], salience, densest[2]))
    if all(ev.episodes_judged == 0 for ev in evidence):
        raise LabelerError(f"cannot name the loud sounds: no episode has {config.min_windows_per_episode} loud windows")
    climbs = [ev.climbs(config) for ev in evidence]
    return [POUR_IN if c else POUR_OUT for c in climbs], evidence


def _climb_score(tracks: WindowTracks, hz: np.ndarray, min_windows: int) -> tuple[float, float, int]:
    """Mean Spearman r of `hz` with time over episodes, Stouffer's combined z, episodes judged."""
    rs, ns = [], []
    for where in tracks.episodes():
        if len(where) < min_windows:
            continue
        rs.append(_spearman(tracks.frame_index[where], hz[where]))
        ns.append(len(where))
    if not rs:
        return 0.0, 0.0, 0
    rs, ns = np.asarray(rs), np.asarray(ns)
    z = float(np.sum(rs * np.sqrt(ns - 1)) / np.sqrt(len(rs)))
    return float(np.average(rs, weights=ns)), z, len(rs)


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra = np.argsort(np.argsort(a)).astype(float)
    rb = np.argsort(np.argsort(b)).astype(float)
    ra -= ra.mean()
    rb -= rb.mean()
    denom = np.sqrt((ra * ra).sum() * (rb * rb).sum())
    return float((ra * rb).sum() / denom) if denom > 0 else 0.0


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


def _split_quiet_loud(level: np.ndarray, config: LabelerConfig) -> tuple[float, float]:
    """Step 1: the level (dB above each recording's floor) above which a window is loud, and the gap."""
    if len(level) < 2 * config.min_loud_windows:
        raise LabelerError(f"too few windows to fit a labeler ({len(level)})")
    threshold = min(_otsu(level), config.max_quiet_db)
    quiet, loud = level[level <= threshold], level[level > threshold]
    gap = float(np.median(loud) - np.median(quiet)) if len(loud) and len(quiet) else 0.0
    if len(loud) < config.min_loud_windows or gap < config.min_loud_gap_db or np.median(loud) < config.min_loud_db:
        raise LabelerError(
            "single-class audio: every window sounds alike (no loud pouring windows stand out from "
            f"the background: {len(loud)} loud windows, median gap {gap:.1f} dB (at least "
            f"{config.min_loud_gap_db} dB needed), loud median {float(np.median(loud)) if len(loud) else 0.0:.1f} dB "
            f"above the floor (at least {config.min_loud_db} dB needed)), so the labeler cannot find noise / "
            "pour-in / pour-out. "
            "Fit it on a dataset that contains pours, then apply it with --labeler_path"
        )
    return threshold, gap


def _refuse_single_class(counts: np.ndarray) -> None:
    """Step 5: a labeling that puts every window in one class has found nothing to learn from."""
    if np.count_nonzero(counts) < 2:
        raise LabelerError(
            f"single-class label set: the fitted labeler calls every window '{LABEL_NAMES[int(np.argmax(counts))]}'"
        )


def _check_window_indices(n_windows: int, episode_index, frame_index) -> tuple[np.ndarray, np.ndarray]:
    episode_index = np.asarray(episode_index).reshape(-1)
    frame_index = np.asarray(frame_index).reshape(-1)
    if not (len(episode_index) == len(frame_index) == n_windows):
        raise LabelerError(
            f"audio ({n_windows}), episode_index ({len(episode_index)}) and "
            f"frame_index ({len(frame_index)}) must have one entry per window"
        )
    return episode_index, frame_index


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
