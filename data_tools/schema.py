"""The one feature set of every ucmr LeRobot dataset (docs/dataset_schema.md explains each key).

Collected, converted and merged datasets all come from `make_features`, so any two of them with the
same image size and sample rate can be merged by LeRobot's `aggregate_datasets`. LeRobot 0.6.1 has
no audio modality, so each frame carries its 50 ms audio window as a plain float32 vector; the
sample rate sits in that feature's `info` and in `meta/ucmr_dataset.json`.

Everything a policy needs lives under `observation.*` or `action` (LeRobot's policy preprocessor
drops other top-level keys); the simulator's ground-truth label is deliberately top level
(`gt_audio_label`), so it reaches evaluation code but never a policy.

Few-shot BC demo datasets (`data_tools.bc_demos`: image, proprioception, action, instruction) have
a second, smaller feature set, `make_bc_features`, with its own check and episode arrays.

The keys, sizes, codes and meta file names are the project's contract constants
(`ucmr_policy.constants`); this module builds the LeRobot features from them, checks datasets
against them, and reads and writes the ucmr sidecar files under `meta/`.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from ucmr_policy.audio.formants import FORMANT_FEATURE_NAMES
from ucmr_policy.constants import (
    ACTION_KEY,
    AUDIO_KEY,
    CONTINUOUS_ACTION_NAMES,
    DATASET_FILE,
    DEFAULT_IMAGE_SIZE,
    DEFAULT_SAMPLE_RATE,
    EPISODES_FILE,
    FORMANTS_KEY,
    GT_LABEL_KEY,
    IMAGE_KEY,
    LABEL_KEY,
    LABEL_NAMES,
    LABELER_FILE,
    MASK_KEY,
    PERFORMER_KEY,
    PERFORMER_NAMES,
    RESONANCE_KEY,
    STATE_DIM,
    STATE_KEY,
    STATE_NAMES,
    WINDOW_S,
    window_samples,
)

SCHEMA_VERSION = 2  # 2: observation.resonance_hz (a version-1 dataset lacks it: re-collect or re-convert)
PLACEHOLDER_LABEL = -1  # label of a frame not yet seen by the labeler (never in a finalized dataset)
NO_GROUND_TRUTH = -1  # gt_audio_label of real recordings

RESONANCE_NAMES = ("resonance_hz",)  # `names` of RESONANCE_KEY: ucmr_policy.audio.listener.resonance_hz_feature

TASK_STRINGS = {
    "explore": "explore at random while holding the container",
    "aux": "wave the empty hand",
}


class DataToolsError(ValueError):
    """Bad input to a data tool (not a bug): the CLIs print it as one line instead of a traceback."""


class SchemaError(DataToolsError):
    """A dataset or input that does not follow the ucmr schema; the message names every problem."""


def make_features(
    image_size: int = DEFAULT_IMAGE_SIZE, sample_rate: int = DEFAULT_SAMPLE_RATE, video: bool = True
) -> dict[str, dict]:
    """LeRobot feature dict of the schema; `video=False` stores PNGs inside the parquet files."""
    if not isinstance(image_size, int) or image_size < 16:
        raise SchemaError(f"image_size must be an int >= 16, got {image_size!r}")
    if not isinstance(sample_rate, int) or sample_rate < 8000:
        raise SchemaError(f"sample_rate must be an int >= 8000 Hz, got {sample_rate!r}")
    n = window_samples(sample_rate)
    return {
        IMAGE_KEY: {
            "dtype": "video" if video else "image",
            "shape": (image_size, image_size, 3),
            "names": ["height", "width", "channels"],
        },
        AUDIO_KEY: {
            "dtype": "float32",
            "shape": (n,),
            "names": None,
            "info": {
                "sample_rate": sample_rate,
                "window_s": WINDOW_S,
                "channels": 1,
                "alignment": "the window ends at the frame timestamp",
            },
        },
        FORMANTS_KEY: {
            "dtype": "float32",
            "shape": (len(FORMANT_FEATURE_NAMES),),
            "names": list(FORMANT_FEATURE_NAMES),
        },
        RESONANCE_KEY: {
            "dtype": "float32",
            "shape": (len(RESONANCE_NAMES),),
            "names": list(RESONANCE_NAMES),
            "info": {"unit": "Hz", "none_heard": 0.0, "source": "ucmr_policy.audio.listener"},
        },
        LABEL_KEY: {
            "dtype": "int64",
            "shape": (1,),
            "names": None,
            "info": {"classes": list(LABEL_NAMES), "source": LABELER_FILE},
        },
        PERFORMER_KEY: {
            "dtype": "int64",
            "shape": (1,),
            "names": None,
            "info": {"classes": [PERFORMER_NAMES[i] for i in range(len(PERFORMER_NAMES))]},
        },
        STATE_KEY: {"dtype": "float32", "shape": (STATE_DIM,), "names": list(STATE_NAMES)},
        MASK_KEY: {"dtype": "float32", "shape": (1,), "names": None},
        ACTION_KEY: {
            "dtype": "float32",
            "shape": (len(CONTINUOUS_ACTION_NAMES),),
            "names": list(CONTINUOUS_ACTION_NAMES),
        },
        GT_LABEL_KEY: {
            "dtype": "int64",
            "shape": (1,),
            "names": None,
            "info": {"classes": list(LABEL_NAMES), "evaluation_only": True, "unknown": NO_GROUND_TRUTH},
        },
    }


def sample_rate_of(features: dict) -> int:
    """The audio sample rate a dataset declares (validated against its window length)."""
    audio = features.get(AUDIO_KEY)
    if audio is None:
        raise SchemaError(f"dataset has no '{AUDIO_KEY}' feature")
    sr = (audio.get("info") or {}).get("sample_rate")
    if not isinstance(sr, int):
        raise SchemaError(f"'{AUDIO_KEY}' has no integer info.sample_rate (got {sr!r})")
    return sr


def check_features(features: dict, *, sample_rate: int | None = None, image_size: int | None = None) -> None:
    """Raise one SchemaError naming every missing or wrong feature (and a wrong sample rate)."""
    problems = []
    missing = [k for k in make_features() if k not in features]
    if missing == [RESONANCE_KEY]:  # everything else there: written before the schema had it
        problems.append(
            f"missing required feature '{RESONANCE_KEY}' (the listener's resonance per frame): the dataset was "
            "written before the schema had it; re-collect it (ucmr-collect) or re-convert its recordings "
            "(ucmr-convert)"
        )
    elif missing:
        problems.append(f"missing required feature(s) {missing}")
    declared_sr = None
    if AUDIO_KEY in features:
        try:
            declared_sr = sample_rate_of(features)
        except SchemaError as err:
            problems.append(str(err))
    if declared_sr is not None:
        n = tuple(features[AUDIO_KEY]["shape"])
        if n != (window_samples(declared_sr),):
            problems.append(
                f"wrong sample rate: '{AUDIO_KEY}' holds {n} samples per window but info says "
                f"{declared_sr} Hz ({WINDOW_S * 1000:.0f} ms = {window_samples(declared_sr)} samples)"
            )
        if sample_rate is not None and declared_sr != sample_rate:
            problems.append(f"wrong sample rate: dataset audio is {declared_sr} Hz, expected {sample_rate} Hz")
    size = None
    if IMAGE_KEY in features:
        shape = tuple(features[IMAGE_KEY]["shape"])
        size = shape[0]
        if features[IMAGE_KEY]["dtype"] not in ("video", "image") or len(shape) != 3 or shape[2] != 3:
            problems.append(f"'{IMAGE_KEY}' must be an HWC RGB video or image, got {features[IMAGE_KEY]}")
    expected = make_features(image_size or size or DEFAULT_IMAGE_SIZE, declared_sr or DEFAULT_SAMPLE_RATE)
    for key, spec in expected.items():
        if key in (IMAGE_KEY, AUDIO_KEY) or key not in features:
            continue
        got = features[key]
        if got["dtype"] != spec["dtype"] or tuple(got["shape"]) != tuple(spec["shape"]):
            problems.append(
                f"'{key}' must be {spec['dtype']} {tuple(spec['shape'])}, got {got['dtype']} {tuple(got['shape'])}"
            )
    if FORMANTS_KEY in features and list(features[FORMANTS_KEY].get("names") or []) != list(FORMANT_FEATURE_NAMES):
        problems.append(
            f"'{FORMANTS_KEY}' names {features[FORMANTS_KEY].get('names')} differ from {list(FORMANT_FEATURE_NAMES)}"
        )
    if RESONANCE_KEY in features and list(features[RESONANCE_KEY].get("names") or []) != list(RESONANCE_NAMES):
        problems.append(
            f"'{RESONANCE_KEY}' names {features[RESONANCE_KEY].get('names')} differ from {list(RESONANCE_NAMES)}"
        )
    if image_size is not None and size is not None and size != image_size:
        problems.append(f"image size is {size}, expected {image_size}")
    if problems:
        raise SchemaError("not a ucmr dataset:\n  - " + "\n  - ".join(problems))


@dataclass
class EpisodeRecord:
    """One line of meta/ucmr_episodes.jsonl: what LeRobot's episode table cannot hold."""

    episode_index: int
    kind: str  # demo | explore | aux
    performer: str  # human | robot
    length: int
    key: str = ""  # stable identity in the collection plan ("demo/0007"); resume skips saved keys
    source: str = "sim"  # "sim" or the converted file name
    task: str | None = None  # simulator task (water | quantitative | sand)
    material: str | None = None
    cup: str | None = None
    outcome: str | None = None  # scripted outcome asked for: success | spill | overpour
    success: bool | None = None  # what the simulator judged at the end (None: unknown)
    target_ml: float | None = None
    target_fraction: float | None = None
    in_target_ml: float | None = None
    spilled_ml: float | None = None
    seed: int | None = None
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict) -> EpisodeRecord:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


def read_episode_records(root: str | Path) -> list[EpisodeRecord]:
    path = Path(root) / EPISODES_FILE
    if not path.exists():
        return []
    with open(path) as fh:
        return [EpisodeRecord.from_dict(json.loads(line)) for line in fh if line.strip()]


def write_episode_records(root: str | Path, records: list[EpisodeRecord]) -> None:
    lines = "".join(json.dumps(asdict(r), sort_keys=True) + "\n" for r in records)
    atomic_write_text(Path(root) / EPISODES_FILE, lines)


def read_dataset_meta(root: str | Path) -> dict:
    path = Path(root) / DATASET_FILE
    return json.loads(path.read_text()) if path.exists() else {}


def write_dataset_meta(root: str | Path, meta: dict) -> None:
    atomic_write_text(Path(root) / DATASET_FILE, json.dumps(meta, indent=2, sort_keys=True, default=_jsonable))


@contextlib.contextmanager
def building_directory(target: Path, purpose: str):
    """Yield a hidden sibling to build `target` in; publish it by rename only if the block succeeds.

    A failure or kill mid-way leaves the old `target` (or none) and no partial dataset behind.
    """
    target = Path(target)
    tmp = target.with_name(f".{target.name}.{purpose}")
    if tmp.exists():
        shutil.rmtree(tmp)  # left by an earlier interrupted run
    try:
        yield tmp
        if target.exists():
            shutil.rmtree(target)
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp.rename(target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write-then-rename, so a kill leaves either the old or the new file, never half of one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


# The per-frame arrays of EpisodeArrays, as stored in a journal file.
_NPZ_ARRAYS = ("image", "audio", "formants", "resonance_hz", "state", "action", "action_mask", "performer", "gt_label")


@dataclass
class EpisodeArrays:
    """One finished episode in memory (T frames), exactly the per-frame features of the schema."""

    image: np.ndarray  # (T, S, S, 3) uint8
    audio: np.ndarray  # (T, n) float32
    formants: np.ndarray  # (T, F) float32
    resonance_hz: np.ndarray  # (T, 1) float32: the listener's air-column resonance, 0 where none is heard
    state: np.ndarray  # (T, STATE_DIM) float32
    action: np.ndarray  # (T, CONTINUOUS_ACTION_DIM) float32
    action_mask: np.ndarray  # (T,) float32
    performer: np.ndarray  # (T,) int64
    gt_label: np.ndarray  # (T,) int64
    task: str
    label: np.ndarray | None = None  # (T,) int64; None -> placeholder until the labeler runs

    def __len__(self) -> int:
        return len(self.image)

    def check(self, features: dict) -> None:
        """Catch a wrong shape here, with the key named, rather than deep inside LeRobot."""
        t = len(self.image)
        if t == 0:
            raise SchemaError("an episode needs at least one frame")
        expect = {
            "image": (t, *features[IMAGE_KEY]["shape"]),
            "audio": (t, *features[AUDIO_KEY]["shape"]),
            "formants": (t, len(FORMANT_FEATURE_NAMES)),
            "resonance_hz": (t, len(RESONANCE_NAMES)),
            "state": (t, STATE_DIM),
            "action": (t, len(CONTINUOUS_ACTION_NAMES)),
            "action_mask": (t,),
            "performer": (t,),
            "gt_label": (t,),
        }
        for name, shape in expect.items():
            got = getattr(self, name).shape
            if tuple(got) != tuple(shape):
                raise SchemaError(f"episode array '{name}' has shape {tuple(got)}, expected {tuple(shape)}")
        if self.image.dtype != np.uint8:
            raise SchemaError(f"images must be uint8, got {self.image.dtype}")
        if not np.all(np.isfinite(self.formants)):
            raise SchemaError("formant features contain NaN or inf")
        if not np.all(np.isfinite(self.resonance_hz)) or np.any(self.resonance_hz < 0):
            raise SchemaError("resonance_hz must be finite and >= 0 (0 where no resonance is heard)")

    def frames(self):
        """Per-frame dicts for `LeRobotDataset.add_frame`."""
        labels = self.label if self.label is not None else np.full(len(self), PLACEHOLDER_LABEL)
        for i in range(len(self)):
            yield {
                IMAGE_KEY: self.image[i],
                AUDIO_KEY: self.audio[i].astype(np.float32, copy=False),
                FORMANTS_KEY: self.formants[i].astype(np.float32, copy=False),
                RESONANCE_KEY: self.resonance_hz[i].astype(np.float32, copy=False),
                LABEL_KEY: np.array([labels[i]], dtype=np.int64),
                PERFORMER_KEY: np.array([self.performer[i]], dtype=np.int64),
                STATE_KEY: self.state[i].astype(np.float32, copy=False),
                MASK_KEY: np.array([self.action_mask[i]], dtype=np.float32),
                ACTION_KEY: self.action[i].astype(np.float32, copy=False),
                GT_LABEL_KEY: np.array([self.gt_label[i]], dtype=np.int64),
                "task": self.task,
            }

    def save_npz(self, path: Path, record: EpisodeRecord) -> None:
        """Journal copy (no pickle); written to a temp name and renamed, so it is all or nothing."""
        save_journal_npz(path, {name: getattr(self, name) for name in _NPZ_ARRAYS}, self.task, record)

    @classmethod
    def load_npz(cls, path: Path) -> tuple[EpisodeArrays, EpisodeRecord]:
        arrays, task, record = load_journal_npz(path, _NPZ_ARRAYS)
        return cls(**arrays, task=task), record


def save_journal_npz(path: Path, arrays: dict[str, np.ndarray], task: str, record: EpisodeRecord) -> None:
    """One journaled episode: its arrays, task string and record in an npz (no pickle), all or nothing."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays, task=np.array(task), record=np.array(json.dumps(asdict(record), default=_jsonable)))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def load_journal_npz(path: Path, names) -> tuple[dict[str, np.ndarray], str, EpisodeRecord]:
    with np.load(path, allow_pickle=False) as z:
        arrays = {name: z[name] for name in names}
        return arrays, str(z["task"]), EpisodeRecord.from_dict(json.loads(str(z["record"])))


def read_journal_record(path: Path) -> EpisodeRecord:
    """The record of a journaled episode, without reading its arrays."""
    with np.load(path, allow_pickle=False) as z:
        return EpisodeRecord.from_dict(json.loads(str(z["record"])))


# --- few-shot BC demo datasets (data_tools.bc_demos) ------------------------------------------------
# A second, smaller feature set: what a behaviour-cloning head learns from (image, proprioception,
# action, and the instruction as LeRobot's per-frame `task`). The state and action sizes are those
# of the source (MetaWorld: 4 + 4, the pour env: 7 joints + 4), named in the feature's `names`.
BC_DATASET_KIND = "bc_demos"  # `kind` in meta/ucmr_dataset.json
_BC_NPZ_ARRAYS = ("image", "state", "action")


def make_bc_features(
    image_size: int, state_names: tuple[str, ...], action_names: tuple[str, ...], video: bool = True
) -> dict[str, dict]:
    """LeRobot feature dict of a BC demo dataset; `video=False` stores PNGs inside the parquet files."""
    problems = []
    if not isinstance(image_size, int) or image_size < 16:
        problems.append(f"image_size must be an int >= 16, got {image_size!r}")
    for what, names in (("state", state_names), ("action", action_names)):
        if not names or len(set(names)) != len(names):
            problems.append(f"{what} names must be non-empty and distinct, got {names!r}")
    if problems:
        raise SchemaError("invalid BC demo features:\n  - " + "\n  - ".join(problems))
    return {
        IMAGE_KEY: {
            "dtype": "video" if video else "image",
            "shape": (image_size, image_size, 3),
            "names": ["height", "width", "channels"],
        },
        STATE_KEY: {"dtype": "float32", "shape": (len(state_names),), "names": list(state_names)},
        ACTION_KEY: {"dtype": "float32", "shape": (len(action_names),), "names": list(action_names)},
    }


def check_bc_features(features: dict) -> None:
    """Raise one SchemaError naming every missing or wrong feature of a BC demo dataset."""
    required = (IMAGE_KEY, STATE_KEY, ACTION_KEY)
    problems = [f"missing required feature {key!r}" for key in required if key not in features]
    if IMAGE_KEY in features:
        spec = features[IMAGE_KEY]
        shape = tuple(spec["shape"])
        if spec["dtype"] not in ("video", "image") or len(shape) != 3 or shape[2] != 3 or shape[0] != shape[1]:
            problems.append(f"'{IMAGE_KEY}' must be a square HWC RGB video or image, got {spec}")
    for key in (STATE_KEY, ACTION_KEY):
        spec = features.get(key)
        if spec is not None and (spec["dtype"] != "float32" or len(tuple(spec["shape"])) != 1):
            problems.append(f"'{key}' must be a float32 vector, got {spec['dtype']} {tuple(spec['shape'])}")
    if problems:
        raise SchemaError("not a BC demo dataset:\n  - " + "\n  - ".join(problems))


@dataclass
class BCEpisodeArrays:
    """One demo in memory (T frames): the per-frame features of `make_bc_features` and its instruction."""

    image: np.ndarray  # (T, S, S, 3) uint8
    state: np.ndarray  # (T, state_dim) float32: proprioception
    action: np.ndarray  # (T, action_dim) float32: the action sent after observing frame t
    task: str  # the natural-language instruction (LeRobot's per-frame `task`)

    def __len__(self) -> int:
        return len(self.image)

    def check(self, features: dict) -> None:
        """Catch a wrong shape here, with the key named, rather than deep inside LeRobot."""
        t = len(self.image)
        problems = [] if t else ["an episode needs at least one frame"]
        expect = {
            "image": (t, *features[IMAGE_KEY]["shape"]),
            "state": (t, *features[STATE_KEY]["shape"]),
            "action": (t, *features[ACTION_KEY]["shape"]),
        }
        for name, shape in expect.items():
            got = tuple(getattr(self, name).shape)
            if got != tuple(shape):
                problems.append(f"episode array '{name}' has shape {got}, expected {tuple(shape)}")
        if self.image.dtype != np.uint8:
            problems.append(f"images must be uint8, got {self.image.dtype}")
        if not (np.all(np.isfinite(self.state)) and np.all(np.isfinite(self.action))):
            problems.append("state or action contains NaN or inf")
        if not isinstance(self.task, str) or not self.task.strip():
            problems.append(f"an episode needs its instruction as task, got {self.task!r}")
        if problems:
            raise SchemaError("bad BC episode:\n  - " + "\n  - ".join(problems))

    def frames(self):
        """Per-frame dicts for `LeRobotDataset.add_frame`."""
        for i in range(len(self)):
            yield {
                IMAGE_KEY: self.image[i],
                STATE_KEY: self.state[i].astype(np.float32, copy=False),
                ACTION_KEY: self.action[i].astype(np.float32, copy=False),
                "task": self.task,
            }

    def save_npz(self, path: Path, record: EpisodeRecord) -> None:
        save_journal_npz(path, {name: getattr(self, name) for name in _BC_NPZ_ARRAYS}, self.task, record)

    @classmethod
    def load_npz(cls, path: Path) -> tuple[BCEpisodeArrays, EpisodeRecord]:
        arrays, task, record = load_journal_npz(path, _BC_NPZ_ARRAYS)
        return cls(**arrays, task=task), record
