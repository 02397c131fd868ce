"""Audio statistics that tell a real pour from a synthetic one (issue 29; `ucmr-audio-realism`).

A real pour is impulsive, broadband splash and bubble transients with a faint air-column ridge under
them; a stationary synthesiser gives smooth filtered noise with clean, strong resonance bands. Each
statistic below measures one side of that difference on the 50 ms windows of a recording
(`constants.WINDOW_S`), and a recording is summarised by the median over its selected windows:

* `crest_factor_db`: peak over RMS of the ~1 ms RMS envelope within a window (`librosa.feature.rms`),
  in dB: high for a window of separate transients, ~3-5 dB for stationary noise.
* `kurtosis`: excess kurtosis of the window's samples (`scipy.stats.kurtosis`): 0 for Gaussian noise.
* `spectral_flatness`: `librosa.feature.spectral_flatness` of the window's mean power spectrum over
  `ANALYSIS_BAND_HZ` (the band every recording has: a phone's AAC or a 44.1 kHz clip is empty above
  it, which would count as a spectral hole). Near 1 for white noise, near 0 for a tone.
* `ridge_salience_db`: how far the strongest spectral ridge stands above its one-octave neighbourhood
  (its level over the neighbourhood's median, dB) in the power spectrum averaged over `SALIENCE_SPAN_S`
  around the window (a slow ridge is seen over a longer stretch than 50 ms). Hand-written: librosa has
  no peak-salience measure.
* `spectral_slope_db_per_octave`: least-squares slope of the window's mean power spectrum (dB) against
  log2 frequency over `SLOPE_BAND_HZ` (numpy's polyfit: librosa has no such slope).
* `onset_rate_hz`: onsets per second (`librosa.onset.onset_detect` on the whole recording, counting
  the onsets that fall in the selected windows, over their duration).

Everything runs at `ANALYSIS_RATE` (recordings are resampled to it first, `librosa.resample`), so the
same statistic means the same on a 48 kHz simulation, a 48 kHz phone track and a 44.1 kHz clip.
"""

from __future__ import annotations

import math

import librosa
import numpy as np
import scipy.stats

from ucmr_policy.constants import WINDOW_S

ANALYSIS_RATE = 22_050  # librosa's default; Nyquist 11 kHz covers every band below
ANALYSIS_BAND_HZ = (100.0, 8000.0)
SLOPE_BAND_HZ = (200.0, 8000.0)
RIDGE_SEARCH_HZ = (250.0, 5000.0)  # air-column modes of cups and glasses; its octave fits the band
ENVELOPE_S = 0.001  # the crest factor's envelope frame
WINDOW_FFT = 512  # per-window spectrum: mean of 512-point frames (23 ms) inside the 50 ms window
SALIENCE_FFT = 2048  # 93 ms frames: 11 Hz bins resolve a ridge at a few hundred Hz
SALIENCE_SPAN_S = 0.25  # the ridge's spectrum is averaged over this stretch around each window
ONSET_FFT, ONSET_HOP = 1024, 256
ONSET_DELTA_DB = 2.0  # an onset's flux stands this far above its local mean (mean log-mel rise, dB)
STATISTIC_NAMES = (
    "crest_factor_db",
    "kurtosis",
    "spectral_flatness",
    "ridge_salience_db",
    "spectral_slope_db_per_octave",
    "onset_rate_hz",
)
_POWER_FLOOR = 1e-20


def analysis_signal(samples: np.ndarray, sample_rate: int) -> np.ndarray:
    """A 1-D recording as float64 at `ANALYSIS_RATE`."""
    x = np.asarray(samples, dtype=np.float64).reshape(-1)
    if sample_rate != ANALYSIS_RATE:
        x = librosa.resample(x, orig_sr=sample_rate, target_sr=ANALYSIS_RATE)
    return x


def window_length() -> int:
    """Samples of one 50 ms window at `ANALYSIS_RATE`."""
    return int(round(WINDOW_S * ANALYSIS_RATE))


def window_rms_db(x: np.ndarray) -> np.ndarray:
    """RMS (dBFS) of each whole 50 ms window of an analysis-rate signal."""
    n = window_length()
    windows = x[: len(x) // n * n].reshape(-1, n)
    return 10 * np.log10(np.mean(windows**2, axis=1) + _POWER_FLOOR)


def loud_windows(x: np.ndarray, margin_db: float = 10.0, quiet_s: float = 0.5) -> np.ndarray:
    """Mask of the 50 ms windows louder than the recording's quietest stretch by `margin_db`.

    The quietest stretch is the `quiet_s` run of windows with the lowest mean power (dB); exact digital
    silence (zero padding) is left out of it. For a clip where pouring fills only part of it, this picks
    the pour without any label.
    """
    level = window_rms_db(x)
    audible = level > 10 * math.log10(_POWER_FLOOR) + 1
    run = max(1, int(round(quiet_s / WINDOW_S)))
    candidates = level[audible] if audible.sum() >= run else level
    floor = float(np.convolve(candidates, np.ones(run) / run, mode="valid").min()) if candidates.size >= run else -200.0
    return level > floor + margin_db


def _window_spectra(x: np.ndarray, n_windows: int) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies, (n_windows, bins) mean power spectrum of the 512-point frames inside each window)."""
    n = window_length()
    hop = WINDOW_FFT // 2
    windows = x[: n_windows * n].reshape(n_windows, n)
    frames = librosa.util.frame(windows, frame_length=WINDOW_FFT, hop_length=hop, axis=-1)  # (W, fft, F)
    spectrum = np.abs(np.fft.rfft(frames * np.hanning(WINDOW_FFT)[None, :, None], axis=1)) ** 2
    return librosa.fft_frequencies(sr=ANALYSIS_RATE, n_fft=WINDOW_FFT), spectrum.mean(axis=2)


def _crest_factor_db(x: np.ndarray, n_windows: int) -> np.ndarray:
    n = window_length()
    frame = max(2, int(round(ENVELOPE_S * ANALYSIS_RATE)))
    envelope = librosa.feature.rms(y=x[: n_windows * n], frame_length=frame, hop_length=frame, center=False)[0]
    per_window = n // frame
    envelope = envelope[: n_windows * per_window].reshape(n_windows, per_window)
    mean_square = np.mean(envelope**2, axis=1) + _POWER_FLOOR
    return 10 * np.log10((np.max(envelope, axis=1) ** 2 + _POWER_FLOOR) / mean_square)


def _flatness(freqs: np.ndarray, spectra: np.ndarray) -> np.ndarray:
    band = (freqs >= ANALYSIS_BAND_HZ[0]) & (freqs <= ANALYSIS_BAND_HZ[1])
    # power=1: the spectra are power already; amin keeps silent bins from dominating the geometric mean.
    return librosa.feature.spectral_flatness(S=spectra[:, band].T, power=1.0, amin=_POWER_FLOOR)[0]


def _slope(freqs: np.ndarray, spectra: np.ndarray) -> np.ndarray:
    band = (freqs >= SLOPE_BAND_HZ[0]) & (freqs <= SLOPE_BAND_HZ[1])
    octaves = np.log2(freqs[band])
    level_db = 10 * np.log10(spectra[:, band] + _POWER_FLOOR)
    return np.polyfit(octaves, level_db.T, 1)[0]


def ridge_salience_db(freqs: np.ndarray, power: np.ndarray) -> np.ndarray:
    """Per spectrum (rows of `power`, linear): max over `RIDGE_SEARCH_HZ` of level minus the median
    level of the bins within half an octave either side (dB)."""
    level = 10 * np.log10(np.atleast_2d(power) + _POWER_FLOOR)
    search = np.flatnonzero((freqs >= RIDGE_SEARCH_HZ[0]) & (freqs <= RIDGE_SEARCH_HZ[1]))
    lows = np.searchsorted(freqs, freqs[search] / math.sqrt(2))
    highs = np.searchsorted(freqs, freqs[search] * math.sqrt(2), side="right")
    best = np.full(level.shape[0], -np.inf)
    for k, lo, hi in zip(search.tolist(), lows.tolist(), highs.tolist(), strict=True):
        best = np.maximum(best, level[:, k] - np.median(level[:, lo:hi], axis=1))
    return best


def _salience(x: np.ndarray, n_windows: int, selected: np.ndarray) -> np.ndarray:
    n = window_length()
    hop = SALIENCE_FFT // 4
    power = np.abs(librosa.stft(x[: n_windows * n], n_fft=SALIENCE_FFT, hop_length=hop)) ** 2  # (bins, frames)
    centres = librosa.frames_to_samples(np.arange(power.shape[1]), hop_length=hop)
    half = SALIENCE_SPAN_S * ANALYSIS_RATE / 2
    freqs = librosa.fft_frequencies(sr=ANALYSIS_RATE, n_fft=SALIENCE_FFT)
    averaged = []
    for w in np.flatnonzero(selected).tolist():
        middle = (w + 0.5) * n
        inside = np.abs(centres - middle) <= half
        averaged.append(power[:, inside].mean(axis=1))
    return ridge_salience_db(freqs, np.array(averaged))


def _onset_rate(x: np.ndarray, n_windows: int, selected: np.ndarray) -> float:
    # Unnormalised: librosa's default scales the envelope to its maximum, which finds "onsets" in the
    # fluctuations of steady noise; the envelope is in dB (log-mel flux), so `ONSET_DELTA_DB` is absolute.
    envelope = librosa.onset.onset_strength(
        y=x[: n_windows * window_length()], sr=ANALYSIS_RATE, n_fft=ONSET_FFT, hop_length=ONSET_HOP
    )
    onsets = librosa.onset.onset_detect(
        onset_envelope=envelope, sr=ANALYSIS_RATE, hop_length=ONSET_HOP, normalize=False, delta=ONSET_DELTA_DB,
        units="samples",
    )  # fmt: skip
    inside = selected[np.minimum(onsets // window_length(), n_windows - 1)]
    return float(inside.sum() / (selected.sum() * WINDOW_S))


def recording_statistics(samples: np.ndarray, sample_rate: int, selected: np.ndarray | None = None) -> dict:
    """Each statistic of `STATISTIC_NAMES`, the median over the recording's selected 50 ms windows.

    `selected`: a boolean per whole 50 ms window of the recording (None: every window). The onset rate
    is one number per recording (onsets in the selected windows per second of them).
    """
    x = analysis_signal(samples, sample_rate)
    n_windows = len(x) // window_length()
    if selected is None:
        selected = np.ones(n_windows, dtype=bool)
    selected = np.asarray(selected, dtype=bool)[:n_windows]
    if selected.size < n_windows:
        selected = np.concatenate((selected, np.zeros(n_windows - selected.size, dtype=bool)))
    if not selected.any():
        raise ValueError("recording_statistics needs at least one selected 50 ms window")
    freqs, spectra = _window_spectra(x, n_windows)
    windows = x[: n_windows * window_length()].reshape(n_windows, -1)
    per_window = {
        "crest_factor_db": _crest_factor_db(x, n_windows)[selected],
        "kurtosis": scipy.stats.kurtosis(windows[selected], axis=1),
        "spectral_flatness": _flatness(freqs, spectra[selected]),
        "ridge_salience_db": _salience(x, n_windows, selected),
        "spectral_slope_db_per_octave": _slope(freqs, spectra[selected]),
    }
    stats = {name: float(np.median(values)) for name, values in per_window.items()}
    stats["onset_rate_hz"] = _onset_rate(x, n_windows, selected)
    stats["n_windows"] = int(selected.sum())
    return {name: stats[name] for name in (*STATISTIC_NAMES, "n_windows")}
