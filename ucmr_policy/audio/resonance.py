"""Per-window numbers of one recording for the labeler, in units that ignore the recording gain.

Pouring into a vessel shortens its air column, so the column's resonance climbs as it fills; a stream
on a table has no column. The labeler (`labeler.py`) decides from these per-window numbers, all
computed from one recording (one episode) at a time:

    level_db     the window's power in the analysis band, in dB above the recording's own noise floor
                 (the median level of its quietest `floor_frames` consecutive windows, 150 ms: one
                 lone quiet window, such as a recording's first, does not set it, and a recording
                 that is nearly all pour still finds its short quiet ends): a phone's gain or
                 distance moves every window by the same number of dB and cancels here.
    salience_db  how far the listener's resonance ridge (`listener.py`: the air column's first mode,
                 tracked through splash) stands above the spectrum around it, as a median over
                 `salience_frames` windows around each (the labeler may look ahead; the listener does not).
    share_db     the largest share of the window's power in any span of 2 * `ridge_half_width_bands`
                 + 1 bands (5 of 16 per octave, a third of an octave), in dB: a cavity resonance
                 carries much of a pour-in window's sound, a broad splash or hiss spreads it; it needs
                 no whitening, so it does not depend on what else the recording holds.
    ridge_hz     the listener's ridge frequency (whether or not it stands out).
    peak_hz      the centre of the span that gives share_db: where the window's sound is densest.

Everything is in dB relative to the recording itself, with a floor relative to its loudest band, so
multiplying the samples by any gain leaves every number unchanged (tested at +-30 dB).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ucmr_policy.audio.listener import ListenerConfig, listen

_FLOOR_BELOW_PEAK_DB = 120.0  # band powers are floored this far below the recording's loudest band


@dataclass(frozen=True)
class ResonanceConfig:
    """Analysis band and resolution of level and share, and the listener that tracks the ridge."""

    min_hz: float = 200.0  # below: mains hum and room rumble, no cup resonance
    max_hz: float = 16000.0  # resonances lie below ~5 kHz; splash and hiss reach far above
    bands_per_octave: int = 16
    ridge_half_width_bands: int = 2  # share_db: the span is 2 * this + 1 bands
    salience_frames: int = 9  # per-window salience: median along the ridge over this many windows
    floor_frames: int = 3  # the noise floor: the median level over this many consecutive windows ...
    floor_percentile: float = 0.0  # ... taken at this percentile of those medians (0: the quietest stretch)
    listener: ListenerConfig = field(default_factory=ListenerConfig)

    @classmethod
    def from_dict(cls, d: dict) -> ResonanceConfig:
        """A saved config (its listener saved as a dict)."""
        return cls(**{**d, "listener": ListenerConfig(**d.get("listener", {}))})

    def to_dict(self) -> dict:
        return asdict(self)

    def problems(self) -> list[str]:
        out = []
        if not 0 < self.min_hz < self.max_hz:
            out.append(f"need 0 < min_hz < max_hz, got {self.min_hz}, {self.max_hz}")
        if self.bands_per_octave < 2:
            out.append(f"bands_per_octave must be >= 2, got {self.bands_per_octave}")
        if self.ridge_half_width_bands < 0:
            out.append(f"ridge_half_width_bands must be >= 0, got {self.ridge_half_width_bands}")
        if self.salience_frames < 1 or self.salience_frames % 2 == 0:
            out.append(f"salience_frames must be a positive odd number, got {self.salience_frames}")
        if self.floor_frames < 1:
            out.append(f"floor_frames must be >= 1, got {self.floor_frames}")
        if not 0 <= self.floor_percentile < 50:
            out.append(f"floor_percentile must be in [0, 50), got {self.floor_percentile}")
        return out


@dataclass(frozen=True)
class ResonanceTrack:
    """Per-window numbers of one recording (see the module docstring); all arrays have shape (T,)."""

    level_db: np.ndarray
    salience_db: np.ndarray
    share_db: np.ndarray
    ridge_hz: np.ndarray
    peak_hz: np.ndarray


def band_edges_hz(sample_rate: int, config: ResonanceConfig) -> np.ndarray:
    """Log-spaced band edges from min_hz up to max_hz (or just below Nyquist)."""
    top = min(config.max_hz, 0.95 * sample_rate / 2.0)
    n = int(np.floor(np.log2(top / config.min_hz) * config.bands_per_octave))
    if n < 2:
        raise ValueError(f"sample rate {sample_rate} Hz leaves no analysis band above {config.min_hz} Hz")
    return config.min_hz * 2.0 ** (np.arange(n + 1) / config.bands_per_octave)


def band_power(windows: np.ndarray, sample_rate: int, edges_hz: np.ndarray) -> np.ndarray:
    """(T, n) windows -> (T, bands) mean power density per log band (Hann, zero-padded to 2n).

    Each band integrates the periodogram between its edges (linear interpolation inside a bin), so a
    band narrower than one FFT bin still gets its share instead of zero or a duplicate.
    """
    windows = np.asarray(windows, dtype=np.float64)
    n = windows.shape[1]
    n_fft = 2 * n
    taper = np.hanning(n + 2)[1:-1]
    power = np.abs(np.fft.rfft(windows * taper, n_fft, axis=1)) ** 2
    cumulative = np.concatenate((np.zeros((len(power), 1)), np.cumsum(power, axis=1)), axis=1)
    bin_hz = sample_rate / n_fft
    position = edges_hz / bin_hz + 0.5  # bin k covers [k - 1/2, k + 1/2) bins
    index = np.clip(np.floor(position).astype(int), 0, power.shape[1] - 1)
    at_edge = cumulative[:, index] + (position - index) * power[:, index]
    return np.diff(at_edge, axis=1) / np.diff(edges_hz)


def track_resonance(windows: np.ndarray, sample_rate: int, config: ResonanceConfig | None = None) -> ResonanceTrack:
    """The `ResonanceTrack` of one recording's (T, n) consecutive windows (see the module docstring)."""
    config = config or ResonanceConfig()
    windows = np.asarray(windows)
    if windows.ndim != 2 or len(windows) == 0:
        raise ValueError(f"windows must be (T, n_samples) with T >= 1, got shape {windows.shape}")
    edges = band_edges_hz(sample_rate, config)
    centres = np.sqrt(edges[:-1] * edges[1:])
    power = band_power(windows, sample_rate, edges)
    floor = max(float(power.max()), 1e-300) * 10.0 ** (-_FLOOR_BELOW_PEAK_DB / 10.0)
    level = 10.0 * np.log10(np.maximum(power.mean(axis=1), floor))
    audible = level > 10.0 * np.log10(floor) + 1e-6
    if audible.any():
        heard = level[audible]
        if len(heard) >= config.floor_frames:  # whole windows only: no edge padding repeats a lone quiet window
            stretches = np.median(np.lib.stride_tricks.sliding_window_view(heard, config.floor_frames), axis=1)
        else:
            stretches = np.median(heard, keepdims=True)
        reference = np.percentile(stretches, config.floor_percentile)
    else:
        reference = level.min()

    ridge = listen(windows, sample_rate, config.listener)
    along = np.where(audible, ridge.salience_db, 0.0)
    band_energy = np.maximum(power, floor) * np.diff(edges)
    cumulative = np.concatenate((np.zeros((len(band_energy), 1)), np.cumsum(band_energy, axis=1)), axis=1)
    k = config.ridge_half_width_bands
    near = cumulative[:, min(2 * k + 1, len(centres)) :] - cumulative[:, : max(len(centres) - 2 * k, 1)]
    densest = np.argmax(near, axis=1)
    share = 10.0 * np.log10(near[np.arange(len(near)), densest] / cumulative[:, -1])
    return ResonanceTrack(
        level_db=(level - reference).astype(np.float32),
        salience_db=_moving_median(along, config.salience_frames).astype(np.float32),
        share_db=_moving_median(share, config.salience_frames).astype(np.float32),
        ridge_hz=ridge.ridge_hz.astype(np.float32),
        peak_hz=centres[np.minimum(densest + k, len(centres) - 1)].astype(np.float32),
    )


def _moving_median(x: np.ndarray, width: int) -> np.ndarray:
    half = width // 2
    padded = np.pad(x, half, mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, width), axis=1)
