"""SYNTHETIC TEST DATA ONLY: pouring recordings built from first principles, not by our synthesizer.

The labeler must not be tested only on `ucmr_policy.audio.synthesis`, whose classes carry exactly
the cues the labeler was designed around. These recordings are made differently: white impact noise
through one two-pole resonator whose centre climbs (a filling vessel's air column), a broadband
"splash" added at `splash_db` relative to the resonated part (a real pour's loudest component is
often not the resonance), a stream on the table as noise through a fixed second-order band-pass, and
a pink background at `background_db` with optional mains hum. Levels are dBFS RMS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from ucmr_policy.audio.realism import pink_noise
from ucmr_policy.constants import DEFAULT_SAMPLE_RATE, NOISE, POUR_IN, POUR_OUT, window_samples


@dataclass(frozen=True)
class Segment:
    label: int
    windows: int
    start_hz: float = 800.0  # pour-in: the resonance climbs from here ...
    end_hz: float = 2400.0  # ... to here over the segment


@dataclass(frozen=True)
class PourRecipe:
    sample_rate: int = DEFAULT_SAMPLE_RATE
    pour_db: float = -20.0  # RMS of a pouring window
    background_db: float = -60.0
    splash_db: float = -6.0  # broadband splash power relative to the resonated power, during pour-in
    resonance_q: float = 8.0
    spill_band_hz: tuple[float, float] = (1500.0, 5000.0)
    hum_db: float | None = None  # mains hum (50 Hz + harmonics) at this level, if given


def _db(level_db: float) -> float:
    return 10.0 ** (level_db / 20.0)


def _resonated(rng: np.random.Generator, segment: Segment, recipe: PourRecipe) -> np.ndarray:
    """White noise through a resonator retuned every window along a geometric climb, unit RMS."""
    n = window_samples(recipe.sample_rate)
    centres = np.geomspace(segment.start_hz, segment.end_hz, segment.windows)
    out, state = np.empty(segment.windows * n), np.zeros(2)
    for i, f in enumerate(centres):
        r = np.exp(-np.pi * f / recipe.resonance_q / recipe.sample_rate)
        a = [1.0, -2 * r * np.cos(2 * np.pi * f / recipe.sample_rate), r * r]
        out[i * n : (i + 1) * n], state = scipy.signal.lfilter([1 - r], a, rng.standard_normal(n), zi=state)
    return out / (np.std(out) + 1e-12)


def pour_recording(
    segments: list[Segment], recipe: PourRecipe | None = None, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """One recording: (T, samples) float64 windows and (T,) int64 labels of the segments given."""
    recipe = recipe or PourRecipe()
    rng = np.random.default_rng(seed)
    n = window_samples(recipe.sample_rate)
    total = sum(s.windows for s in segments) * n
    audio = _db(recipe.background_db) * pink_noise(rng, total)
    if recipe.hum_db is not None:
        t = np.arange(total) / recipe.sample_rate
        hum = sum(np.sin(2 * np.pi * 50.0 * k * t + k) / k for k in (1, 2, 3, 5))
        audio += _db(recipe.hum_db) * hum / np.std(hum)
    labels, start = [], 0
    for segment in segments:
        span = slice(start * n, (start + segment.windows) * n)
        if segment.label == POUR_IN:
            resonance = _resonated(rng, segment, recipe)
            splash = _db(recipe.splash_db) * rng.standard_normal(len(resonance))
            sound = resonance + splash
            audio[span] += _db(recipe.pour_db) * sound / np.std(sound)
        elif segment.label == POUR_OUT:
            sos = scipy.signal.butter(2, recipe.spill_band_hz, "bandpass", fs=recipe.sample_rate, output="sos")
            spill = scipy.signal.sosfilt(sos, rng.standard_normal(segment.windows * n))
            audio[span] += _db(recipe.pour_db) * spill / np.std(spill)
        elif segment.label != NOISE:
            raise ValueError(f"unknown label {segment.label}")
        labels += [segment.label] * segment.windows
        start += segment.windows
    return audio.reshape(-1, n), np.asarray(labels, dtype=np.int64)


def pour_dataset(
    layouts: list[list[Segment]], recipe: PourRecipe | None = None, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Several recordings: (N, samples) audio, labels, episode_index, frame_index."""
    audio, labels, episodes, frames = [], [], [], []
    for e, layout in enumerate(layouts):
        a, y = pour_recording(layout, recipe, seed=seed * 1000 + e)
        audio.append(a)
        labels.append(y)
        episodes.append(np.full(len(y), e))
        frames.append(np.arange(len(y)))
    return tuple(np.concatenate(x) for x in (audio, labels, episodes, frames))


def mixed_layouts(n: int, rng_seed: int = 0) -> list[list[Segment]]:
    """`n` recordings: quiet lead-in, then pour-in, a spill, or pour-in followed by a spill."""
    rng = np.random.default_rng(rng_seed)
    out = []
    for i in range(n):
        lead, tail = int(rng.integers(10, 30)), int(rng.integers(10, 30))
        start = float(rng.uniform(500, 1000))
        pour_in = Segment(POUR_IN, int(rng.integers(60, 120)), start, start * float(rng.uniform(2.0, 3.5)))
        spill = Segment(POUR_OUT, int(rng.integers(30, 80)))
        body = [[pour_in], [spill], [pour_in, spill]][i % 3]
        out.append([Segment(NOISE, lead), *body, Segment(NOISE, tail)])
    return out


def pour_in_layouts(n: int, rng_seed: int = 0) -> list[list[Segment]]:
    """`n` recordings of one kind of sound: quiet lead-in, a pour-in climbing 1.8-3x, quiet tail."""
    rng = np.random.default_rng(rng_seed)
    out = []
    for _ in range(n):
        start = float(rng.uniform(400, 900))
        pour = Segment(POUR_IN, int(rng.integers(60, 140)), start, start * float(rng.uniform(1.8, 3.0)))
        out.append([Segment(NOISE, int(rng.integers(10, 30))), pour, Segment(NOISE, int(rng.integers(10, 30)))])
    return out
