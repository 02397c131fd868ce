"""Opening, validating and bulk-reading ucmr datasets (local root or Hub repo id).

Reading a dataset's frames lives here and nowhere else: consumers (policy and encoder data, inspect,
the labelling step in `finalize`, recipes) import their readers from this module; `schema` below it
holds the format (keys, features, the ucmr meta files).

`validate_dataset` is the single gate every consumer passes (push, merge, inspect, encoder
training): it raises one SchemaError that names each problem, e.g. a missing feature, a wrong
sample rate, unlabeled frames or a single-class label set.

The bulk readers go around `LeRobotDataset.__getitem__` on purpose: reading a column from parquet
and decoding each video file once in order is the floor that per-item random access is measured
against (benchmarks/data_speed.py), and what loading a whole training set needs.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.dataset as pa_ds
import pyarrow.parquet as pq

from data_tools.schema import (
    PLACEHOLDER_LABEL,
    SchemaError,
    check_features,
    read_dataset_meta,
    read_episode_records,
    sample_rate_of,
)
from ucmr_policy.constants import (
    DATASET_FILE,
    EPISODES_FILE,
    IMAGE_KEY,
    LABEL_KEY,
    LABEL_NAMES,
    LABELER_FILE,
    NUM_CLASSES,
)


def resolve_root(root: str | Path | None = None, repo_id: str | None = None) -> Path:
    """Local root of a dataset: `root` itself, or the Hub repo's snapshot (downloaded once)."""
    if root is not None:
        root = Path(root)
        if not (root / "meta" / "info.json").exists():
            raise SchemaError(f"{root} is not a LeRobot dataset (no meta/info.json)")
        return root
    if repo_id is None:
        raise SchemaError("give a dataset root or a repo id")
    return Path(open_dataset(repo_id=repo_id).root)


def open_dataset(repo_id: str | None = None, root: str | Path | None = None, **kwargs):
    """`LeRobotDataset` by Hub repo id (downloaded to the LeRobot cache) or from a local root."""
    from lerobot.datasets import LeRobotDataset

    if repo_id is None and root is None:
        raise SchemaError("give a dataset root or a repo id")
    return LeRobotDataset(repo_id or f"local/{Path(root).name}", root=root, **kwargs)


def validate_dataset(root: str | Path, *, min_label_classes: int = 2, require_finalized: bool = True) -> dict:
    """Check a dataset against the schema; returns a short summary or raises one SchemaError."""
    from lerobot.datasets import LeRobotDatasetMetadata

    root = resolve_root(root)
    meta = LeRobotDatasetMetadata(f"local/{root.name}", root=root)
    check_features(meta.features)
    problems = []
    sr = sample_rate_of(meta.features)
    ucmr = read_dataset_meta(root)
    if require_finalized and ucmr.get("state") != "finalized":
        problems.append(
            f"not finalized ({DATASET_FILE} state={ucmr.get('state')!r}): run ucmr-collect to the end "
            "or data_tools.finalize"
        )
    if ucmr.get("sample_rate") not in (None, sr):
        problems.append(f"wrong sample rate: {DATASET_FILE} says {ucmr['sample_rate']} Hz, the audio feature {sr} Hz")
    records = read_episode_records(root)
    if len(records) != meta.total_episodes:
        problems.append(f"{EPISODES_FILE} lists {len(records)} episodes, the dataset has {meta.total_episodes}")
    labels = read_columns(root, [LABEL_KEY])[LABEL_KEY]
    if len(labels) != meta.total_frames:
        problems.append(f"data files hold {len(labels)} frames, meta/info.json says {meta.total_frames}")
    problems += _label_problems(labels, min_label_classes)
    problems += _labeler_problems(root, sr, require_finalized)
    if meta.features[IMAGE_KEY]["dtype"] == "video":
        problems += _video_problems(root)
    if problems:
        raise SchemaError(f"{root} is not a valid ucmr dataset:\n  - " + "\n  - ".join(problems))
    present = sorted(set(np.unique(labels).tolist()) & set(range(NUM_CLASSES)))
    return {
        "root": str(root),
        "episodes": meta.total_episodes,
        "frames": meta.total_frames,
        "sample_rate": sr,
        "labels": {LABEL_NAMES[c]: int(np.sum(labels == c)) for c in present},
    }


def _label_problems(labels: np.ndarray, min_label_classes: int) -> list[str]:
    problems = []
    if np.any(labels == PLACEHOLDER_LABEL):
        problems.append(
            f"{int(np.sum(labels == PLACEHOLDER_LABEL))} frames have no audio label yet "
            f"({PLACEHOLDER_LABEL}): the labeler has not run"
        )
    bad = sorted(set(np.unique(labels).tolist()) - {PLACEHOLDER_LABEL, *range(NUM_CLASSES)})
    if bad:
        problems.append(f"audio labels outside 0..{NUM_CLASSES - 1}: {bad}")
    present = sorted(set(np.unique(labels).tolist()) & set(range(NUM_CLASSES)))
    if len(labels) and len(present) < min_label_classes:
        problems.append(
            f"single-class label set: every frame is {[LABEL_NAMES[c] for c in present]} "
            f"(need >= {min_label_classes} of {list(LABEL_NAMES)})"
        )
    return problems


def _labeler_problems(root: Path, sample_rate: int, require_finalized: bool) -> list[str]:
    path = root / LABELER_FILE
    if not path.exists():
        return [f"no fitted labeler saved ({LABELER_FILE})"] if require_finalized else []
    try:  # any labeler version: the labels it wrote stay valid data after the labeler changes
        labeler_sr = int(json.loads(path.read_text())["sample_rate"])
    except (ValueError, KeyError, TypeError) as err:
        return [f"{LABELER_FILE} is unreadable: {err!r}"]
    if labeler_sr != sample_rate:
        return [
            f"wrong sample rate: the saved labeler was fitted on {labeler_sr} Hz audio, the dataset is {sample_rate} Hz"
        ]
    return []


def _video_problems(root: Path) -> list[str]:
    videos = sorted((root / "videos").rglob("*.mp4"))
    if not videos:
        return ["image feature is video but there are no video files"]
    return [f"empty video file {v.relative_to(root)}" for v in videos if v.stat().st_size == 0]


def data_files(root: Path) -> list[Path]:
    """The data parquet files of a LeRobot v3 dataset, in file order."""
    return sorted((Path(root) / "data").glob("*/*.parquet"))


def read_columns(root: str | Path, columns: list[str]) -> dict[str, np.ndarray]:
    """Numeric columns of every frame, in `index` order, straight from parquet (no video decode)."""
    files = data_files(Path(root))
    if not files:
        raise SchemaError(f"{root} has no data files (data/*/*.parquet): is it a LeRobot v3 dataset?")
    cols = list(dict.fromkeys(["index", *columns]))
    tables = [pq.read_table(f, columns=cols) for f in files]
    table = pa.concat_tables(tables)
    out = {}
    for name in cols:
        col = table.column(name).combine_chunks()
        if pa.types.is_list(col.type) or pa.types.is_fixed_size_list(col.type):
            width = len(col[0]) if len(col) else 0
            out[name] = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), width)
        else:
            out[name] = col.to_numpy(zero_copy_only=False)
    order = np.argsort(out["index"], kind="stable")
    return {k: v[order] for k, v in out.items()}


def read_episode_columns(root: str | Path, episode_index: int, columns: list[str]) -> dict[str, np.ndarray]:
    """Columns of one episode only (pyarrow predicate pushdown: no need to read the whole audio)."""
    dataset = pa_ds.dataset([str(p) for p in data_files(Path(root))], format="parquet")
    cols = list(dict.fromkeys(["frame_index", *columns]))
    table = dataset.to_table(columns=cols, filter=pa_ds.field("episode_index") == episode_index)
    out = {}
    for name in cols:
        col = table.column(name).combine_chunks()
        if hasattr(col.type, "value_type"):
            width = len(col[0]) if len(col) else 0
            out[name] = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), width)
        elif name == IMAGE_KEY:
            out[name] = col
        else:
            out[name] = col.to_numpy(zero_copy_only=False)
    order = np.argsort(out["frame_index"])
    return {k: (v.take(order) if not isinstance(v, np.ndarray) else v[order]) for k, v in out.items()}


def _decode_png_column(col) -> np.ndarray:
    from PIL import Image

    return np.stack([np.asarray(Image.open(io.BytesIO(item["bytes"].as_py())).convert("RGB")) for item in col])


def _resize(frames: np.ndarray, size: int | None) -> np.ndarray:
    if size is None or frames.shape[1] == size:
        return frames
    from PIL import Image

    return np.stack([np.asarray(Image.fromarray(f).resize((size, size), Image.BILINEAR)) for f in frames])


def iter_episode_frames(root: str | Path, image_size: int | None = None):
    """Yield (episode_index, frames (T, S, S, 3) uint8) for every episode, decoding each file once."""
    from lerobot.datasets import LeRobotDatasetMetadata

    root = Path(root)
    meta = LeRobotDatasetMetadata(f"local/{root.name}", root=root)
    if meta.features[IMAGE_KEY]["dtype"] == "image":
        for path in data_files(root):
            table = pq.read_table(path, columns=["episode_index", "frame_index", IMAGE_KEY])
            eps = table.column("episode_index").to_numpy()
            for ep in np.unique(eps):
                sel = np.flatnonzero(eps == ep)
                part = table.take(sel)
                order = np.argsort(part.column("frame_index").to_numpy())
                yield int(ep), _resize(_decode_png_column(part.column(IMAGE_KEY).take(order)), image_size)
        return
    import av

    episodes = meta.episodes
    key = IMAGE_KEY
    by_file: dict[tuple[int, int], list[int]] = {}
    for i in range(len(episodes)):
        ep = episodes[i]
        by_file.setdefault((ep[f"videos/{key}/chunk_index"], ep[f"videos/{key}/file_index"]), []).append(i)
    for (chunk, file), rows in sorted(by_file.items()):
        path = root / meta.video_path.format(video_key=key, chunk_index=chunk, file_index=file)
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            decoded = [(f.time, f.to_ndarray(format="rgb24")) for f in container.decode(stream)]
        times = np.array([t for t, _ in decoded])
        for i in sorted(rows, key=lambda r: episodes[r]["episode_index"]):
            ep = episodes[i]
            start = float(ep[f"videos/{key}/from_timestamp"])
            first = int(np.searchsorted(times, start - 0.5 / meta.fps))
            n = int(ep["length"])
            frames = np.stack([decoded[first + j][1] for j in range(n)])
            yield int(ep["episode_index"]), _resize(frames, image_size)


def episode_instructions(root: str | Path) -> dict[int, str]:
    """episode_index -> its LeRobot `task` string (the instruction a policy trained by lerobot-train sees
    as batch["task"]), from the frames' `task_index` and `meta/tasks.parquet`."""
    root = Path(root)
    tasks = pq.read_table(root / "meta" / "tasks.parquet").to_pandas()
    by_index = {int(i): str(t) for t, i in zip(tasks.index, tasks["task_index"], strict=True)}
    cols = read_columns(root, ["episode_index", "task_index"])
    out: dict[int, str] = {}
    for ep, ti in zip(cols["episode_index"].tolist(), cols["task_index"].tolist(), strict=True):
        if out.setdefault(int(ep), by_index[int(ti)]) != by_index[int(ti)]:
            raise ValueError(f"episode {ep} of {root} has frames of two tasks")
    return out
