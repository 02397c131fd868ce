"""Formant features of short audio windows (paper §3.1, Fig. 3; the sound: docs/simulation.md, "Sound").

Formants are the spectral regions where a resonant cavity concentrates energy; for a pour into a
cup they are the air-column modes, which rise as the cup fills. Features per window:

    f1..f4       formant frequencies in Hz, ascending; a missing formant is MISSING_FORMANT_HZ (0)
    b1..b4       their bandwidths in Hz; a missing one is MISSING_BANDWIDTH_HZ (the widest kept)
    energy_db    mean power of the raw window in dB re full scale, floored at SILENCE_DB
    centroid_hz  full-band spectral centroid (0 on all-zero input): it separates the bright sand
                 hiss, which lies above the formant band, from pour-in

Method: selective linear prediction (Makhoul 1975). One zero-padded FFT of the Hann-windowed
samples gives the power spectrum; its 0..max_formant_hz part, tilted by the pre-emphasis
response, is inverse-transformed into the autocorrelation of that band alone. That equals LPC on
the signal decimated to 2 * max_formant_hz, without running a resampler (which alone would cost
more than the whole feature), and the same spectrum yields the centroid. A batched Toeplitz solve gives
the predictor; its roots (companion-matrix eigenvalues, batched) are the candidate formants.

A candidate is kept only if it is a resonance rather than an artefact of a noise-excited 50 ms
window: bandwidth <= max_bandwidth_hz, a local peak of the LPC envelope (a broad pole on the
skirt of a strong one is a shoulder, the usual spurious "F1" below the air column), and within
max_drop_db of the strongest kept peak. These choices and the default LPC order were tuned on
simulated pours and on noise through known resonators (measured: the lowest formant lies within
15% of the air-column mode in 88-100% of single 50 ms pour-in windows over fills of 10-90%).

Everything is vectorised over a batch of windows, and nothing can come out NaN or infinite:
zero or silent input simply has no formants.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.fft

DEFAULT_MAX_FORMANT_HZ = 6000.0  # covers the air-column band (~1.2 kHz empty .. ~4.1 kHz full)
DEFAULT_MIN_FORMANT_HZ = 200.0  # below this: motor hum and room rumble, not a cup resonance
DEFAULT_MAX_BANDWIDTH_HZ = 700.0  # wider poles model tilt or noise; a sand-damped mode is ~550
DEFAULT_MAX_DROP_DB = 20.0  # weaker envelope peaks are bubble pops or noise, not the cavity
DEFAULT_PRE_EMPHASIS_HZ = 50.0  # as Praat: first-order pre-emphasis from 50 Hz up
HZ_PER_POLE_PAIR = 1200.0  # default order: one pole pair per 1.2 kHz of band (10 for 6 kHz);
# higher orders fit the periodogram noise of a 50 ms window as narrow spurious formants.
MISSING_FORMANT_HZ = 0.0
MISSING_BANDWIDTH_HZ = DEFAULT_MAX_BANDWIDTH_HZ
SILENCE_DB = -120.0
_ENERGY_FLOOR = 10.0 ** (SILENCE_DB / 10.0)
_CONDITIONING = 1e-9  # relative white-noise floor added to r[0]: keeps the Toeplitz solve well posed


def formant_feature_names(n_formants: int = 4) -> tuple[str, ...]:
    """Names of the feature vector for `n_formants` formants (frequencies, bandwidths, 2 more)."""
    return (
        tuple(f"f{i}" for i in range(1, n_formants + 1))
        + tuple(f"b{i}" for i in range(1, n_formants + 1))
        + ("energy_db", "centroid_hz")
    )


FORMANT_FEATURE_NAMES: tuple[str, ...] = formant_feature_names(4)


def formant_features(
    window: np.ndarray,
    sample_rate: int,
    *,
    n_formants: int = 4,
    max_formant_hz: float = DEFAULT_MAX_FORMANT_HZ,
    min_formant_hz: float = DEFAULT_MIN_FORMANT_HZ,
    max_bandwidth_hz: float = DEFAULT_MAX_BANDWIDTH_HZ,
    max_drop_db: float = DEFAULT_MAX_DROP_DB,
    lpc_order: int | None = None,
    pre_emphasis_hz: float = DEFAULT_PRE_EMPHASIS_HZ,
) -> np.ndarray:
    """Features of one window: float32 of shape (2 * n_formants + 2,), see the module docstring."""
    window = np.asarray(window)
    if window.ndim != 1:
        raise ValueError(f"window must be 1-D (n_samples,), got shape {window.shape}")
    return formant_features_batch(
        window[None, :],
        sample_rate,
        n_formants=n_formants,
        max_formant_hz=max_formant_hz,
        min_formant_hz=min_formant_hz,
        max_bandwidth_hz=max_bandwidth_hz,
        max_drop_db=max_drop_db,
        lpc_order=lpc_order,
        pre_emphasis_hz=pre_emphasis_hz,
    )[0]


def formant_features_batch(
    windows: np.ndarray,
    sample_rate: int,
    *,
    n_formants: int = 4,
    max_formant_hz: float = DEFAULT_MAX_FORMANT_HZ,
    min_formant_hz: float = DEFAULT_MIN_FORMANT_HZ,
    max_bandwidth_hz: float = DEFAULT_MAX_BANDWIDTH_HZ,
    max_drop_db: float = DEFAULT_MAX_DROP_DB,
    lpc_order: int | None = None,
    pre_emphasis_hz: float = DEFAULT_PRE_EMPHASIS_HZ,
) -> np.ndarray:
    """Features of N equal-length windows (N, n) -> float32 (N, 2 * n_formants + 2)."""
    windows = np.asarray(windows)
    _validate(windows, sample_rate, n_formants, max_formant_hz, min_formant_hz, max_bandwidth_hz)
    x = windows.astype(np.float64, copy=False)
    n_windows, n = x.shape
    band_edge_hz = min(max_formant_hz, sample_rate / 2.0)
    if lpc_order is None:
        order = max(4, 2 * round(band_edge_hz / HZ_PER_POLE_PAIR))
    elif int(lpc_order) != lpc_order or lpc_order < 2:
        raise ValueError(f"lpc_order must be an integer >= 2, got {lpc_order!r}")
    else:
        order = int(lpc_order)
    plan = _plan(n, float(sample_rate), float(band_edge_hz), order, float(pre_emphasis_hz))

    power = np.abs(np.fft.rfft(x * plan.taper, plan.n_fft, axis=1)) ** 2
    total = power.sum(axis=1)
    has_power = total > 0
    centroid = np.where(has_power, power @ plan.bin_hz / np.where(has_power, total, 1.0), 0.0)
    energy_db = 10.0 * np.log10(np.maximum(np.mean(x * x, axis=1), _ENERGY_FLOOR))

    autocorrelation = (power[:, : plan.band_bins] * plan.emphasis) @ plan.cosines
    predictor = _linear_predictor(autocorrelation, order)
    freqs, bandwidths = _poles(predictor, plan.band_rate)
    is_peak, level_db = _envelope_peaks(predictor, freqs, bandwidths, plan.band_rate)
    keep = is_peak & (freqs >= min_formant_hz) & (freqs <= max_formant_hz)
    keep &= bandwidths <= max_bandwidth_hz
    strongest = np.max(np.where(keep, level_db, -np.inf), axis=1, keepdims=True)
    keep &= level_db >= strongest - max_drop_db

    freqs = np.where(keep, freqs, np.inf)
    ranked = np.argsort(freqs, axis=1)[:, :n_formants]
    rows = np.arange(n_windows)[:, None]
    f, b = freqs[rows, ranked], bandwidths[rows, ranked]
    if f.shape[1] < n_formants:  # fewer poles than requested formants
        pad = ((0, 0), (0, n_formants - f.shape[1]))
        f = np.pad(f, pad, constant_values=np.inf)
        b = np.pad(b, pad)
    missing = ~np.isfinite(f)
    f = np.where(missing, MISSING_FORMANT_HZ, f)
    b = np.where(missing, MISSING_BANDWIDTH_HZ, b)
    features = np.concatenate((f, b, energy_db[:, None], centroid[:, None]), axis=1)
    return features.astype(np.float32)


def _validate(
    windows: np.ndarray,
    sample_rate: float,
    n_formants: int,
    max_formant_hz: float,
    min_formant_hz: float,
    max_bandwidth_hz: float,
) -> None:
    if windows.ndim != 2:
        raise ValueError(f"windows must be 2-D (n_windows, n_samples), got shape {windows.shape}")
    if windows.shape[0] == 0 or windows.shape[1] == 0:
        raise ValueError(f"windows must not be empty, got shape {windows.shape}")
    if windows.dtype == np.bool_ or not np.issubdtype(windows.dtype, np.number):
        raise ValueError(f"windows must hold real numbers, got dtype {windows.dtype}")
    if np.iscomplexobj(windows):
        raise ValueError(f"windows must hold real numbers, got dtype {windows.dtype}")
    if not np.all(np.isfinite(windows)):
        raise ValueError("windows contain NaN or infinite samples")
    is_number = isinstance(sample_rate, (int, float, np.number)) and not isinstance(sample_rate, bool)
    if not is_number or not np.isfinite(sample_rate) or sample_rate <= 0:
        raise ValueError(f"sample_rate must be a positive number, got {sample_rate!r}")
    if int(n_formants) != n_formants or n_formants < 1:
        raise ValueError(f"n_formants must be a positive integer, got {n_formants!r}")
    if not (np.isfinite(max_formant_hz) and 0 <= min_formant_hz < max_formant_hz):
        raise ValueError(f"need 0 <= min_formant_hz < max_formant_hz, got {min_formant_hz!r}, {max_formant_hz!r}")
    if not max_bandwidth_hz > 0:
        raise ValueError(f"max_bandwidth_hz must be positive, got {max_bandwidth_hz!r}")


class _Plan:
    """Per-shape constants: taper, FFT size, band-limited cosine basis, pre-emphasis tilt."""

    def __init__(self, n: int, sample_rate: float, band_edge_hz: float, order: int, pre_emphasis_hz: float):
        self.taper = np.hanning(n + 2)[1:-1]  # no zero end points: a 1-sample window still counts
        # Zero-pad to >= 2n so |X|^2 is the spectrum of the linear (not circular) autocorrelation;
        # a 5-smooth length (4800 for 2400 samples) is ~2x cheaper than the next power of two.
        self.n_fft = scipy.fft.next_fast_len(max(2 * n, 2 * (order + 2)), real=True)
        bin_width = sample_rate / self.n_fft
        self.bin_hz = np.arange(self.n_fft // 2 + 1) * bin_width
        last_bin = min(max(int(round(band_edge_hz / bin_width)), order + 1), self.n_fft // 2)
        self.band_bins = last_bin + 1
        self.band_rate = 2.0 * last_bin * bin_width  # sample rate of the band; its edge is a bin
        # Inverse DFT of the even spectrum over [0, edge]: r[m] = sum_k w_k P_k cos(pi m k / K).
        k = np.arange(self.band_bins)
        weights = np.where((k == 0) | (k == last_bin), 0.5, 1.0)
        self.cosines = weights[:, None] * np.cos(np.pi * np.outer(k, np.arange(order + 1)) / last_bin)
        alpha = np.exp(-2.0 * np.pi * pre_emphasis_hz / sample_rate)
        omega = 2.0 * np.pi * self.bin_hz[: self.band_bins] / sample_rate
        self.emphasis = 1.0 + alpha * alpha - 2.0 * alpha * np.cos(omega)  # |1 - alpha z^-1|^2


@lru_cache(maxsize=32)
def _plan(n: int, sample_rate: float, band_edge_hz: float, order: int, pre_emphasis_hz: float) -> _Plan:
    return _Plan(n, sample_rate, band_edge_hz, order, pre_emphasis_hz)


def _linear_predictor(autocorrelation: np.ndarray, order: int) -> np.ndarray:
    """Normal equations of LPC over a batch: (N, order + 1) autocorrelations -> a (a[:, 0] = 1).

    One batched Toeplitz solve (what Levinson-Durbin computes, without a Python loop per order).
    A silent row gets the trivial predictor [1, 0, ...], whose roots all sit at 0 (no formants).
    """
    r = autocorrelation.copy()
    silent = r[:, 0] <= 0
    r[silent] = 0.0
    r[silent, 0] = 1.0
    r[:, 0] *= 1.0 + _CONDITIONING
    lags = np.abs(np.arange(order)[:, None] - np.arange(order)[None, :])
    coefficients = np.linalg.solve(r[:, lags], -r[:, 1:, None])[..., 0]
    return np.concatenate((np.ones((r.shape[0], 1)), coefficients), axis=1)


def _poles(predictor: np.ndarray, band_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Pole frequencies (inf where a pole is no formant candidate) and bandwidths, in Hz."""
    n_windows, order = predictor.shape[0], predictor.shape[1] - 1
    companion = np.zeros((n_windows, order, order))
    companion[:, 0, :] = -predictor[:, 1:]
    companion[:, np.arange(1, order), np.arange(order - 1)] = 1.0
    poles = np.linalg.eigvals(companion)
    # One candidate per conjugate pair (upper half-plane); real poles are tilt, not resonances.
    freqs = np.where(poles.imag > 1e-9, np.angle(poles) * band_rate / (2.0 * np.pi), np.inf)
    bandwidths = -np.log(np.maximum(np.abs(poles), 1e-12)) * band_rate / np.pi
    return freqs, bandwidths


def _envelope_peaks(
    predictor: np.ndarray, freqs: np.ndarray, bandwidths: np.ndarray, band_rate: float
) -> tuple[np.ndarray, np.ndarray]:
    """Whether the LPC envelope 1/|A| has a local peak at each pole, and its level there in dB."""
    order = predictor.shape[1] - 1
    finite = np.isfinite(freqs)
    centre = np.where(finite, freqs, 0.0)
    step = np.maximum(np.where(finite, np.abs(bandwidths), 0.0) / 2.0, 10.0)
    probes = np.stack((centre - step, centre, centre + step), axis=-1)  # (N, poles, 3)
    delays = np.exp(-2j * np.pi / band_rate * probes.reshape(len(probes), -1, 1) * np.arange(order + 1))
    response = (delays @ predictor[:, :, None]).reshape(probes.shape)  # A(e^jw) at each probe
    magnitude = np.maximum(np.abs(response), 1e-300)
    is_peak = finite & (magnitude[..., 1] <= magnitude[..., 0]) & (magnitude[..., 1] <= magnitude[..., 2])
    return is_peak, -20.0 * np.log10(magnitude[..., 1])
