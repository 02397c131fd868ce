"""Finalize a dataset: fit the unsupervised labeler on its formants and write the audio labels.

LeRobot wants every feature in every frame, but the labeler needs the whole dataset's windows before
it can name anything. So frames are written with the placeholder label -1 and this step rewrites
that one column in place: each data parquet file is rewritten to a temp file and renamed, its
per-episode statistics in `meta/episodes/` and the dataset statistics in `meta/stats.json` are
recomputed for the label. The fitted labeler is a pure function of the formants, so a rerun after an
interruption writes exactly the same labels (finalize is idempotent).
"""

from __future__ import annotations

import logging
import os
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from data_tools.card import write_local_card
from data_tools.dataset import data_files, read_columns
from data_tools.schema import (
    PLACEHOLDER_LABEL,
    SCHEMA_VERSION,
    EpisodeRecord,
    SchemaError,
    check_features,
    read_dataset_meta,
    read_episode_records,
    sample_rate_of,
    write_dataset_meta,
)
from data_tools.store import crash_point
from ucmr_policy.audio.labeler import AudioLabeler, LabelerConfig, WindowTracks, accuracy_table, track_windows
from ucmr_policy.audio.resonance import ResonanceConfig
from ucmr_policy.constants import (
    AUDIO_KEY,
    EPISODES_FILE,
    GT_LABEL_KEY,
    IMAGE_KEY,
    LABEL_KEY,
    LABEL_NAMES,
    LABELER_FILE,
    NUM_CLASSES,
)

logger = logging.getLogger(__name__)


def read_tracks(
    root: str | Path, config: ResonanceConfig | None = None, sample_rate: int | None = None
) -> WindowTracks:
    """The resonance tracks of every frame, in `index` order, reading one data file's audio at a time
    (an episode split over two files is tracked whole once its last file is read). `sample_rate`:
    the dataset's, when the caller has read its metadata already."""
    if sample_rate is None:
        from lerobot.datasets import LeRobotDatasetMetadata

        sample_rate = sample_rate_of(LeRobotDatasetMetadata(f"local/{Path(root).name}", root=Path(root)).features)
    parts, pending = [], None
    for path in data_files(Path(root)):
        table = pq.read_table(path, columns=["index", "episode_index", "frame_index", AUDIO_KEY])
        audio = table.column(AUDIO_KEY).combine_chunks()
        chunk = {
            "index": table.column("index").to_numpy(),
            "episode_index": table.column("episode_index").to_numpy(),
            "frame_index": table.column("frame_index").to_numpy(),
            "audio": audio.flatten().to_numpy(zero_copy_only=False).reshape(len(audio), -1),
        }
        if pending is not None:
            chunk = {k: np.concatenate((pending[k], chunk[k])) for k in chunk}
        done = chunk["episode_index"] != chunk["episode_index"][np.argmax(chunk["index"])]
        pending = {k: v[~done] for k, v in chunk.items()}
        if done.any():
            parts.append(_tracks_of(chunk, done, sample_rate, config))
    if pending is not None and len(pending["index"]):
        parts.append(_tracks_of(pending, np.ones(len(pending["index"]), bool), sample_rate, config))
    if not parts:
        raise SchemaError(f"{root} has no data files (data/*/*.parquet): is it a LeRobot v3 dataset?")
    index = np.concatenate([i for i, _ in parts])
    order = np.argsort(index, kind="stable")
    return WindowTracks.concat([t for _, t in parts]).select(order)


def _tracks_of(chunk: dict, rows: np.ndarray, sample_rate: int, config) -> tuple[np.ndarray, WindowTracks]:
    tracks = track_windows(
        chunk["audio"][rows], chunk["episode_index"][rows], chunk["frame_index"][rows], sample_rate, config
    )
    return chunk["index"][rows], tracks


def _replace_file(path: Path, transform) -> None:
    """Rewrite one parquet file row group by row group (schema and grouping kept), atomically."""
    pf = pq.ParquetFile(path)
    tmp = path.with_name(path.name + ".tmp")
    writer = pq.ParquetWriter(tmp, pf.schema_arrow, compression="snappy")
    try:
        for i in range(pf.num_row_groups):
            writer.write_table(transform(pf.read_row_group(i)))
    finally:
        writer.close()
    os.replace(tmp, path)


def write_labels(root: str | Path, labels_by_index: np.ndarray, label_feature: dict) -> None:
    """Put labels (indexed by the global frame `index`) into the data, episode stats and stats.json."""
    from lerobot.datasets.compute_stats import aggregate_stats, compute_episode_stats
    from lerobot.datasets.io_utils import load_stats, write_stats

    root = Path(root)
    labels_by_index = np.asarray(labels_by_index, dtype=np.int64)

    def relabel(table: pa.Table) -> pa.Table:
        idx = table.column("index").to_numpy()
        i = table.schema.get_field_index(LABEL_KEY)
        return table.set_column(i, table.schema.field(i), pa.array(labels_by_index[idx], type=pa.int64()))

    for path in data_files(root):
        _replace_file(path, relabel)
        crash_point("relabel_file")

    episode_stats = []
    prefix = f"stats/{LABEL_KEY}/"

    def restat(table: pa.Table) -> pa.Table:
        starts = table.column("dataset_from_index").to_numpy()
        ends = table.column("dataset_to_index").to_numpy()
        per_ep = [
            compute_episode_stats({LABEL_KEY: labels_by_index[s:e]}, {LABEL_KEY: label_feature})[LABEL_KEY]
            for s, e in zip(starts, ends, strict=True)
        ]
        episode_stats.extend({LABEL_KEY: s} for s in per_ep)
        for name in table.schema.names:
            if name.startswith(prefix):
                stat = name[len(prefix) :]
                i = table.schema.get_field_index(name)
                values = [np.asarray(s[stat]).reshape(-1).tolist() for s in per_ep]
                table = table.set_column(i, table.schema.field(i), pa.array(values, type=table.schema.field(i).type))
        return table

    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        _replace_file(path, restat)
    stats = load_stats(root) or {}
    stats[LABEL_KEY] = aggregate_stats(episode_stats)[LABEL_KEY]
    write_stats(stats, root)


def finalize_dataset(
    root: str | Path,
    repo_id: str | None = None,
    *,
    labeler_path: str | Path | None = None,
    labeler_config: LabelerConfig | None = None,
    extra_meta: dict | None = None,
    write_card: bool = True,
) -> dict:
    """Fit (or load) the labeler, label every frame, record accuracy and metadata; returns a report."""
    from lerobot.datasets import LeRobotDatasetMetadata

    root = Path(root)
    meta = LeRobotDatasetMetadata(repo_id or f"local/{root.name}", root=root)
    check_features(meta.features)
    sample_rate = sample_rate_of(meta.features)
    cols = read_columns(root, ["episode_index", GT_LABEL_KEY])
    if len(cols["index"]) != meta.total_frames:
        raise SchemaError(
            f"{root}: data files hold {len(cols['index'])} frames, meta/info.json says {meta.total_frames}"
        )
    labels, labeler = _label_every_frame(root, meta, cols, sample_rate, labeler_path, labeler_config)
    images = root / "images"  # LeRobot's per-frame staging PNGs; empty once every episode is saved
    if images.is_dir() and not any(p.is_file() for p in images.rglob("*")):
        shutil.rmtree(images)

    records = read_episode_records(root)
    if len(records) != meta.total_episodes:
        raise SchemaError(f"{root}: {EPISODES_FILE} has {len(records)} episodes, the dataset {meta.total_episodes}")
    kind_of = np.array([r.kind for r in sorted(records, key=lambda r: r.episode_index)])
    accuracy = _accuracy(labels, cols[GT_LABEL_KEY], kind_of[cols["episode_index"]])
    dataset_meta = _finalized_meta(
        root,
        meta,
        records,
        labels,
        accuracy,
        labeler,
        repo_id=repo_id,
        labeler_path=labeler_path,
        extra_meta=extra_meta,
    )
    write_dataset_meta(root, dataset_meta)
    if write_card:
        write_local_card(root)
    overall = accuracy.get("all", {}).get("accuracy") if accuracy else None
    logger.info(
        "finalized %s: %d episodes, %d frames, labeler accuracy %s",
        root,
        meta.total_episodes,
        meta.total_frames,
        "n/a" if overall is None else f"{overall:.3f}",
    )
    return {
        "episodes": meta.total_episodes,
        "frames": meta.total_frames,
        "labeler_accuracy": overall,
        "accuracy": accuracy,
        "label_counts": dataset_meta["label_counts"],
        "label_counts_by_episode": _counts_by_episode(labels, cols["episode_index"]),
        "kinds_found": dataset_meta["labeler"]["kinds_found"],
    }


def _label_every_frame(
    root: Path,
    meta,
    cols: dict[str, np.ndarray],
    sample_rate: int,
    labeler_path: str | Path | None,
    labeler_config: LabelerConfig | None,
) -> tuple[np.ndarray, AudioLabeler]:
    """Fit the labeler on the dataset's audio (or load `labeler_path`), write its labels and save it.

    Returns the labels in the order of `cols` (frame `index` order) and the labeler.
    """
    if labeler_path:
        labeler = AudioLabeler.load(labeler_path)
        labeler.check_sample_rate(sample_rate)
        tracks = read_tracks(root, labeler.resonance_config(), sample_rate)
    else:
        labeler_config = labeler_config or LabelerConfig()
        tracks = read_tracks(root, labeler_config.resonance, sample_rate)
        labeler = AudioLabeler.fit(tracks, sample_rate, labeler_config)
    labels = labeler.predict(tracks)
    labels_by_index = np.full(int(cols["index"].max()) + 1, PLACEHOLDER_LABEL, dtype=np.int64)
    labels_by_index[cols["index"]] = labels
    write_labels(root, labels_by_index, meta.features[LABEL_KEY])
    labeler.save(root / LABELER_FILE)
    return labels, labeler


def _finalized_meta(
    root: Path,
    meta,
    records: list[EpisodeRecord],
    labels: np.ndarray,
    accuracy: dict,
    labeler: AudioLabeler,
    *,
    repo_id: str | None,
    labeler_path: str | Path | None,
    extra_meta: dict | None,
) -> dict:
    """The new dataset meta file: what was there, the caller's provenance, and the finalize results."""
    previous = read_dataset_meta(root)
    return {
        **previous,
        **(extra_meta or {}),
        "schema_version": SCHEMA_VERSION,
        "state": "finalized",
        "repo_id": repo_id or previous.get("repo_id"),
        "sample_rate": sample_rate_of(meta.features),
        "fps": meta.fps,
        "image_size": int(meta.features[IMAGE_KEY]["shape"][0]),
        "image_storage": meta.features[IMAGE_KEY]["dtype"],
        "episodes": meta.total_episodes,
        "frames": meta.total_frames,
        "counts": _counts(records),
        "label_counts": {LABEL_NAMES[i]: int(c) for i, c in enumerate(np.bincount(labels, minlength=NUM_CLASSES))},
        "labeler": {
            "file": LABELER_FILE,
            "version": labeler.version,
            "fitted_here": not labeler_path,
            "source": str(labeler_path) if labeler_path else None,
            "kinds_found": labeler.report.get("kinds_found"),
            "accuracy_vs_simulator": accuracy,
        },
    }


def _counts_by_episode(labels: np.ndarray, episodes: np.ndarray) -> dict[str, dict[str, int]]:
    """Windows of each class per episode: what a user checks first on their own recordings."""
    out = {}
    for e in np.unique(episodes):
        counts = np.bincount(labels[episodes == e], minlength=NUM_CLASSES)
        out[str(int(e))] = {LABEL_NAMES[i]: int(c) for i, c in enumerate(counts)}
    return out


def _accuracy(labels: np.ndarray, gt: np.ndarray, kinds: np.ndarray) -> dict:
    """Against the simulator's ground truth where it exists (gt >= 0); empty for real recordings."""
    known = gt >= 0
    if not known.any():
        return {}
    out = {"all": accuracy_table(labels[known], gt[known])}
    for kind in sorted(set(kinds[known].tolist())):
        sel = known & (kinds == kind)
        out[kind] = accuracy_table(labels[sel], gt[sel])
    return out


def _counts(records) -> dict:
    c = Counter()
    for r in records:
        c[f"{r.kind}/{r.performer}"] += 1
        if r.kind == "demo" and r.outcome is not None:
            c[f"demo/outcome={r.outcome}"] += 1
            if r.success is not None:
                c[f"demo/success={str(r.success).lower()}"] += 1
    return dict(sorted(c.items()))
