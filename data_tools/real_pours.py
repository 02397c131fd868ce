"""The real pour recordings the project develops and tests against (`tests/data/real_pours/`).

Nine licensed recordings (README there): one phone video trimmed to the pour, with its container
measured, and eight ESC-50 "pouring_water" clips of unknown containers, in which pouring fills part of
the 5 s. They are the only real pour audio we have, so anything that must hold on real sound is
measured on them; our synthesiser's sound through a simulated phone chain is no evidence about it.

`real_pours_dir()` finds them: `$UCMR_REAL_POURS`, else the project's copy, else `../shared/data/
real_pours/` beside the checkout; None where none exists (tests skip with that reason).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from data_tools.media import read_audio

_PROJECT_ROOT = Path(__file__).resolve().parent.parent
PHONE_CLIP = "sound_of_water_example.mp4"
ESC50_FOLDER = "esc50_pouring"
CM = 0.01


@dataclass(frozen=True)
class Container:
    """An upright cylinder-like vessel: inner radius (mean of bottom and top) and net height, metres."""

    radius_m: float
    height_m: float


@dataclass(frozen=True)
class RealPour:
    """One recording: mono samples at the asked rate, and its container where it was measured."""

    name: str
    samples: np.ndarray
    sample_rate: int
    container: Container | None  # None: not measured (the ESC-50 clips)
    trimmed: bool  # True: the whole clip is pouring (the phone clip); False: pouring fills part of it


def real_pours_dir() -> Path | None:
    """Where the recordings are, or None (see the module docstring)."""
    candidates = [os.environ.get("UCMR_REAL_POURS")] if os.environ.get("UCMR_REAL_POURS") else []
    candidates += [
        _PROJECT_ROOT / "tests" / "data" / "real_pours",
        _PROJECT_ROOT.parent / "shared" / "data" / "real_pours",
    ]
    for c in candidates:
        if (Path(c) / PHONE_CLIP).is_file():
            return Path(c)
    return None


def phone_container(folder: Path) -> Container:
    """The phone clip's container from its metadata (cm): radius from the mean inner diameter."""
    meta = json.loads((folder / PHONE_CLIP).with_suffix(".json").read_text())["measurements"]
    return Container(
        radius_m=(meta["diameter_bottom"] + meta["diameter_top"]) / 4.0 * CM, height_m=meta["net_height"] * CM
    )


def load_real_pours(sample_rate: int, folder: Path | None = None) -> list[RealPour]:
    """Every recording, phone clip first, resampled to `sample_rate` and mixed to mono."""
    folder = folder or real_pours_dir()
    if folder is None:
        raise FileNotFoundError("no real pour recordings: set UCMR_REAL_POURS or restore tests/data/real_pours/")
    phone = read_audio(folder / PHONE_CLIP, sample_rate)
    out = [RealPour(PHONE_CLIP, phone.samples, sample_rate, phone_container(folder), trimmed=True)]
    for path in sorted((folder / ESC50_FOLDER).glob("*.wav")):
        track = read_audio(path, sample_rate)
        out.append(RealPour(f"{ESC50_FOLDER}/{path.name}", track.samples, sample_rate, None, trimmed=False))
    return out


def as_windows(samples: np.ndarray, window: int) -> np.ndarray:
    """(T, window) consecutive windows of a recording; a partial last window is dropped."""
    n = len(samples) // window
    return np.asarray(samples[: n * window], np.float32).reshape(n, window)
