"""The listener: how full the cup sounds, and whether the stream is missing it, from the microphone alone.

Pouring into a vessel shortens its air column, so the column's first mode f = c / 4(L + 0.6a) rises
as it fills (`physics.air_column_resonances`). On real pours that resonance is weak: impulsive
splash and bubble transients, broadband and short, dominate any one 50 ms window, and a per-window
peak picker lands on them. Three things pull the ridge out, all causal (a window's numbers depend
on it and earlier windows only, so the robot can use them online and a dataset stores the same):

1. **the median of the last `context_windows` band power spectra** (250 ms): a transient lifts one or two
   windows, the resonance sounds in all of them; the per-bin median over time is the "harmonic" half
   of harmonic-percussive separation (Fitzgerald 2010; librosa's `decompose.hpss` uses a centred median
   filter, which would need future windows, so it is done here causally);
2. **whitening on a log-frequency grid** (`bands_per_octave`): the level above a running median over
   `envelope_octaves` around each band, so room colour, the splash's slope and gain cancel; the
   salience of a band is its whitened level plus `third_mode_weight` of the band an octave and a
   half above (a closed-open pipe's next mode is 3 f: it confirms the first, and stops the tracker
   from locking onto the third mode);
3. **a forward-only ridge path** (the Viterbi recursion without traceback): at each window the band
   ending the best path, which may rise `max_rise_bands` or fall `max_fall_bands` per window at
   `move_penalty_db` per band, or jump anywhere for `jump_penalty_db`; a filling vessel's mode moves
   slowly, a splash peak does not persist.

Per window the listener reports `resonance_hz` (the ridge's frequency, parabolically refined, or 0
where its salience is under `min_salience_db`: nothing stands out, no resonance is heard),
`salience_db` and `level_db` (the window's power in dB above the quietest stretch heard so far,
`floor_windows` windows long). From those: `fill_estimate` (ml, with its standard deviation) given
the container, through `physics.fill_ml_from_resonance`; `pour_out_heard` (loud water sound with no
cavity resonance: the stream is hitting the table).

`ResonanceListener` runs window by window (the robot's loop); `listen` runs a whole recording and
gives the same numbers (tested). Nothing here reads the simulator's truth.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ucmr_policy.constants import WINDOW_S
from ucmr_policy.physics import air_column_resonances, cylinder_capacity_ml, fill_ml_from_resonance

_TINY = 1e-30
SILENCE_DB = -100.0  # window levels (dBFS) are floored here: digital silence must not set the noise floor


@dataclass(frozen=True)
class ListenerConfig:
    """Analysis settings (see the module docstring); chosen on the annotated real clip and simulated
    development episodes, then frozen before the held-out measurements."""

    min_hz: float = 250.0  # lowest first mode tracked (a 30 cm column); hum and rumble lie below
    max_hz: float = 6000.0  # highest (a nearly full 200 ml cup sounds near 4 kHz)
    fft_resolution_hz: float = 6.0  # zero-padded FFT bin spacing (8192 points at 48 kHz)
    context_windows: int = 5  # median over this many windows (250 ms)
    bands_per_octave: int = 24  # a resonance is ~1/10 octave wide; finer grids cost more and track no better
    envelope_octaves: float = 1.0  # whitening: the median over this span around each band
    third_mode_weight: float = 0.5
    max_rise_bands: int = 2  # per 50 ms window: 1/12 octave, faster than any filling vessel ...
    max_fall_bands: int = 1  # ... and a little slack downwards for estimation noise
    move_penalty_db: float = 0.5
    jump_penalty_db: float = 20.0
    min_salience_db: float = 8.0  # a ridge this far above its surroundings is a resonance ...
    min_level_db: float = 10.0  # ... in a window this far above the floor (a motor's whine is quieter)
    floor_windows: int = 3  # level_db: above the quietest stretch of this many windows heard so far
    loud_db: float = 15.0  # pour-out: at least this far above the floor ...
    fill_windows: int = 20  # fill estimate: a line through the last this many resonant windows (1 s) ...
    min_heard_run: int = 3  # ... each within a run of this many heard windows (a clatter is one window) ...
    max_drop_fraction: float = 0.1  # ... and not this far (of the cup) below the estimate: a cup does not empty
    mode_tolerance: float = 0.03  # ... and within this fraction of the cup's empty..full modes (else not its column)
    max_fill_rate_ml_s: float = 60.0  # the line's slope is capped here (a pour faster than any stream is noise)

    def problems(self) -> list[str]:
        out = []
        if not 0 < self.min_hz < self.max_hz:
            out.append(f"need 0 < min_hz < max_hz, got {self.min_hz}, {self.max_hz}")
        for name in ("fft_resolution_hz", "envelope_octaves"):
            if not getattr(self, name) > 0:
                out.append(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("context_windows", "bands_per_octave", "floor_windows", "fill_windows"):
            if getattr(self, name) < 1:
                out.append(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("max_rise_bands", "max_fall_bands", "move_penalty_db", "jump_penalty_db", "third_mode_weight"):
            if getattr(self, name) < 0:
                out.append(f"{name} must be >= 0, got {getattr(self, name)}")
        return out

    def __post_init__(self) -> None:
        problems = self.problems()
        if problems:
            raise ValueError("bad listener config: " + "; ".join(problems))

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ListenedTrack:
    """Per-window numbers of one recording; arrays of shape (T,), float32."""

    resonance_hz: np.ndarray  # 0 where no resonance is heard
    salience_db: np.ndarray
    level_db: np.ndarray
    ridge_hz: np.ndarray  # the ridge's frequency whether or not it stands out

    @property
    def heard(self) -> np.ndarray:
        return self.resonance_hz > 0


class _Analysis:
    """The per-sample-rate constants: FFT size, taper, log grid and the bins each band integrates."""

    def __init__(self, window: int, sample_rate: int, config: ListenerConfig):
        self.config = config
        self.n_fft = max(int(2 ** np.ceil(np.log2(sample_rate / config.fft_resolution_hz))), window)
        self.taper = np.hanning(window + 2)[1:-1]
        bin_hz = sample_rate / self.n_fft
        top = min(3.0 * config.max_hz * 2 ** (1 / config.bands_per_octave), 0.95 * sample_rate / 2)
        if top <= config.min_hz * 2:
            raise ValueError(f"sample rate {sample_rate} Hz leaves no band above {config.min_hz} Hz")
        bpo = config.bands_per_octave
        n_bands = int(np.floor(np.log2(top / config.min_hz) * bpo))
        edges = config.min_hz * 2.0 ** ((np.arange(n_bands + 1) - 0.5) / bpo)
        self.centres = config.min_hz * 2.0 ** (np.arange(n_bands) / bpo)
        self.edge_pos = edges / bin_hz + 0.5  # in cumulative-bin units: bin k covers [k - 1/2, k + 1/2)
        self.edge_width = np.diff(self.edge_pos)
        self.n_track = int(np.sum(self.centres <= config.max_hz))  # bands a first mode may sit in
        self.third = int(round(np.log2(3.0) * bpo))
        self.half_env = max(1, int(round(config.envelope_octaves * bpo / 2)))

    def band_power(self, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(T, n) windows -> (T, bands) mean power density per log band, and (T,) each window's power.

        Each band integrates the periodogram between its edges (linear inside a bin), so a band
        narrower than one FFT bin still gets its share."""
        power = np.abs(np.fft.rfft(windows * self.taper, self.n_fft, axis=-1)) ** 2
        cumulative = np.concatenate((np.zeros((len(power), 1)), np.cumsum(power, axis=1)), axis=1)
        index = np.clip(np.floor(self.edge_pos).astype(int), 0, cumulative.shape[1] - 2)
        frac = self.edge_pos - index
        at_edges = cumulative[:, index] + frac * (cumulative[:, index + 1] - cumulative[:, index])
        total = cumulative[:, -1] / (self.n_fft * np.sum(self.taper**2))
        return np.diff(at_edges, axis=1) / self.edge_width, total

    def salience(self, band: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(T, bands) context-median band power -> (T, n_track) path score and whitened level."""
        log_band = 10.0 * np.log10(np.maximum(band, _TINY))
        white = log_band - _moving_median(log_band, self.half_env)
        n, k = self.n_track, self.third
        upper = np.zeros((len(white), n))
        avail = max(0, min(n, white.shape[1] - k))
        upper[:, :avail] = np.maximum(white[:, k : k + avail], 0.0)
        return white[:, :n] + self.config.third_mode_weight * upper, white[:, :n]


def _moving_median(x: np.ndarray, half: int) -> np.ndarray:
    """Median over +-half bands (edges repeated), per row."""
    padded = np.pad(x, ((0, 0), (half, half)), mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1, axis=1), axis=-1)


class ResonanceListener:
    """Window-by-window listener (the robot's loop); `listen` gives the same numbers for a recording.

    `streams` recordings that start together (the envs of one rollout) are heard side by side: the
    state carries a leading stream axis, and `listen_streams` runs a step of every stream in one pass
    (the same numbers as one listener per stream, tested; the vector env's audio, batched)."""

    def __init__(self, sample_rate: int, window: int, config: ListenerConfig | None = None, streams: int = 1):
        self.config = config or ListenerConfig()
        self.sample_rate, self.window, self.streams = int(sample_rate), int(window), int(streams)
        if self.streams < 1:
            raise ValueError(f"streams must be >= 1, got {streams}")
        self._a = _Analysis(self.window, self.sample_rate, self.config)
        c = self.config
        self._moves = np.arange(-c.max_fall_bands, c.max_rise_bands + 1)
        self._move_cost = np.abs(self._moves) * c.move_penalty_db
        n = self._a.n_track
        sources = np.arange(n)[None, :] - self._moves[:, None]
        self._valid = (sources >= 0) & (sources < n)
        self._sources = np.clip(sources, 0, n - 1)
        self.reset()

    def reset(self) -> None:
        s = self.streams
        self._recent = np.zeros((s, 0, len(self._a.centres)))  # the last context_windows - 1 band powers
        self._levels = np.zeros((s, 0))  # the last floor_windows levels
        self._floor = np.full(s, np.inf)
        self._score: np.ndarray | None = None  # (streams, n_track)

    def listen(self, window: np.ndarray) -> tuple[float, float, float, float]:
        """One window (one stream) -> (resonance_hz, salience_db, level_db, ridge_hz)."""
        self._require_streams(1)
        return tuple(float(v[0, 0]) for v in self._step(np.asarray(window, np.float64)[None, None]))

    def listen_chunk(self, windows: np.ndarray) -> ListenedTrack:
        """Consecutive (T, n) windows of one stream, continuing from the last one heard (a step's audio) ->
        their track; the same numbers as `listen` one by one, computed together."""
        self._require_streams(1)
        windows = np.asarray(windows, np.float64)
        if windows.ndim != 2 or windows.shape[1] != self.window:
            raise ValueError(f"windows must be (T, {self.window}) samples, got shape {windows.shape}")
        return ListenedTrack(*(np.asarray(v[0], np.float32) for v in self._step(windows[None])))

    def listen_streams(self, windows: np.ndarray) -> ListenedTrack:
        """(streams, T, n) consecutive windows of every stream -> a track of (streams, T) arrays."""
        windows = np.asarray(windows, np.float64)
        if windows.ndim != 3 or windows.shape[0] != self.streams or windows.shape[2] != self.window:
            raise ValueError(f"windows must be ({self.streams}, T, {self.window}) samples, got shape {windows.shape}")
        return ListenedTrack(*(np.asarray(v, np.float32) for v in self._step(windows)))

    def _require_streams(self, count: int) -> None:
        if self.streams != count:
            raise ValueError(f"this listener hears {self.streams} streams: use listen_streams")

    def _step(self, windows: np.ndarray) -> tuple[np.ndarray, ...]:
        """Run consecutive (S, T, n) windows through the state; per-window (S, T) arrays out."""
        c, a = self.config, self._a
        s, t_count = windows.shape[:2]
        bands, power = a.band_power(windows.reshape(s * t_count, -1))
        bands, power = bands.reshape(s, t_count, -1), power.reshape(s, t_count)
        history = np.concatenate([self._recent, bands], axis=1)
        start, k = self._recent.shape[1], c.context_windows
        if start + t_count >= k:  # every window with a full context: one batched median
            full = np.median(np.lib.stride_tricks.sliding_window_view(history, k, axis=1), axis=-1)
        first_full = k - 1 - start  # windows before this one see a shorter context (a recording's start)
        median = np.empty_like(bands)
        for t in range(min(max(first_full, 0), t_count)):
            median[:, t] = np.median(history[:, : start + t + 1], axis=1)
        if first_full < t_count:
            lo = max(first_full, 0)
            median[:, lo:] = full[:, start + lo - (k - 1) :]
        self._recent = history[:, -(k - 1) :] if k > 1 else history[:, :0]
        path_score, white = a.salience(median.reshape(s * t_count, -1))
        path_score, white = path_score.reshape(s, t_count, -1), white.reshape(s, t_count, -1)

        level = 10.0 * np.log10(np.maximum(power, 10.0 ** (SILENCE_DB / 10.0)))
        out_level = np.empty((s, t_count))
        for t in range(t_count):
            kept = self._levels[:, max(0, self._levels.shape[1] - (c.floor_windows - 1)) :]
            self._levels = np.concatenate([kept, level[:, t : t + 1]], axis=1)
            if self._levels.shape[1] == c.floor_windows:
                self._floor = np.minimum(self._floor, np.median(self._levels, axis=1))
            floor = np.where(np.isfinite(self._floor), self._floor, np.median(self._levels, axis=1))
            out_level[:, t] = level[:, t] - floor

        best_band = np.empty((s, t_count), dtype=np.int64)
        for t in range(t_count):
            if self._score is None:
                score = path_score[:, t].copy()
            else:
                from_sources = self._score[:, self._sources] - self._move_cost[:, None]  # (S, moves, n_track)
                moved = np.where(self._valid, from_sources, -np.inf).max(axis=1)
                score = np.maximum(moved, self._score.max(axis=1, keepdims=True) - c.jump_penalty_db) + path_score[:, t]
            self._score = score - score.max(axis=1, keepdims=True)
            best_band[:, t] = np.argmax(score, axis=1)

        flat_white, flat_band = white.reshape(s * t_count, -1), best_band.reshape(-1)
        salience = flat_white[np.arange(len(flat_band)), flat_band].reshape(s, t_count)
        offset = _parabolic_offset(flat_white, flat_band).reshape(s, t_count)
        ridge = a.centres[best_band] * 2.0 ** (offset / c.bands_per_octave)
        resonance = np.where((salience >= c.min_salience_db) & (out_level >= c.min_level_db), ridge, 0.0)
        return resonance, salience, out_level, ridge


def _parabolic_offset(white: np.ndarray, band: np.ndarray) -> np.ndarray:
    """Sub-band offset (in bands, within +-0.5) of the peak at `band` from its two neighbours."""
    rows = np.arange(len(band))
    lo = white[rows, np.maximum(band - 1, 0)]
    mid = white[rows, band]
    hi = white[rows, np.minimum(band + 1, white.shape[1] - 1)]
    denom = lo - 2 * mid + hi
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.where(denom < 0, 0.5 * (lo - hi) / denom, 0.0)
    return np.clip(offset, -0.5, 0.5)


def listen(windows: np.ndarray, sample_rate: int, config: ListenerConfig | None = None) -> ListenedTrack:
    """A whole recording's (T, n) consecutive windows -> its `ListenedTrack` (the same numbers as feeding
    `ResonanceListener` one window at a time)."""
    windows = np.asarray(windows, np.float64)
    if windows.ndim != 2 or len(windows) == 0:
        raise ValueError(f"windows must be (T, n_samples) with T >= 1, got shape {windows.shape}")
    if not np.all(np.isfinite(windows)):
        raise ValueError("audio contains NaN or inf samples")
    return ResonanceListener(sample_rate, windows.shape[1], config).listen_chunk(windows)


def resonance_hz_feature(windows: np.ndarray, sample_rate: int, config: ListenerConfig | None = None) -> np.ndarray:
    """(T, 1) float32: the dataset feature `observation.resonance_hz` of one episode's windows."""
    return listen(windows, sample_rate, config).resonance_hz[:, None].astype(np.float32)


@dataclass(frozen=True)
class FillEstimate:
    """Per window: the volume the cup sounds to hold (ml) and its standard deviation (ml)."""

    ml: np.ndarray
    std_ml: np.ndarray


class FillTracker:
    """The causal fill estimate of one recording, window by window (see `fill_estimate`)."""

    def __init__(self, radius_m: float, height_m: float, config: ListenerConfig | None = None):
        self.radius_m, self.height_m, self.config = radius_m, height_m, config or ListenerConfig()
        self.capacity_ml = cylinder_capacity_ml(radius_m, height_m)
        self._step = 2.0 ** (1.0 / self.config.bands_per_octave)
        self._lag = (self.config.context_windows - 1) / 2.0  # the context median hears this many windows late
        tol = self.config.mode_tolerance
        self._lowest_hz = air_column_resonances(height_m, radius_m, 1)[0] * (1 - tol)  # the empty cup's mode
        self._highest_hz = air_column_resonances(0.0, radius_m, 1)[0] * (1 + tol)  # the full cup's
        self._max_slope_ml = self.config.max_fill_rate_ml_s * WINDOW_S
        self.reset()

    def reset(self) -> None:
        self._t = 0
        self._run = 0  # consecutive heard windows up to the last one
        self._times: list[int] = []
        self._fills: list[float] = []
        self._ml, self._std = 0.0, self.capacity_ml / np.sqrt(12.0)  # unheard: empty, uniform on the cup

    def update(self, resonance_hz: np.ndarray) -> FillEstimate:
        """The next windows' `resonance_hz` -> the estimate at each of them."""
        c = self.config
        hz = np.asarray(resonance_hz, np.float64).reshape(-1)
        per_window = fill_ml_from_resonance(hz, self.radius_m, self.height_m)
        resolution = np.abs(fill_ml_from_resonance(hz * np.sqrt(self._step), self.radius_m, self.height_m) - per_window)
        ml, std = np.empty(len(hz)), np.empty(len(hz))
        for i in range(len(hz)):
            self._run = self._run + 1 if hz[i] > 0 else 0
            drop = self._fills and per_window[i] < self._ml - c.max_drop_fraction * self.capacity_ml
            this_cup = self._lowest_hz <= hz[i] <= self._highest_hz
            if self._run >= c.min_heard_run and this_cup and not drop:
                self._times = [*self._times[-(c.fill_windows - 1) :], self._t]
                self._fills = [*self._fills[-(c.fill_windows - 1) :], float(per_window[i])]
                self._ml, self._std = self._line(float(resolution[i]))
            ml[i], std[i] = self._ml, self._std
            self._t += 1
        return FillEstimate(ml.astype(np.float32), std.astype(np.float32))

    def _line(self, resolution: float) -> tuple[float, float]:
        times, fills = np.asarray(self._times, float) - self._times[-1], np.asarray(self._fills)
        if len(times) >= 3:
            slope, intercept = np.polyfit(times, fills, 1)
            residual = fills - (intercept + slope * times)
            inliers = np.abs(residual) <= 3.0 * 1.4826 * max(float(np.median(np.abs(residual))), 1e-6)  # 3 robust sigma
            if inliers.sum() >= 3 and not inliers.all():  # once more without the outliers (a jump to a splash)
                slope, intercept = np.polyfit(times[inliers], fills[inliers], 1)
                residual = fills[inliers] - (intercept + slope * times[inliers])
            scatter = float(np.sqrt(np.sum(residual**2) / max(len(residual) - 2, 1) / len(residual)))
            intercept += min(max(slope, 0.0), self._max_slope_ml) * self._lag
        else:
            intercept, scatter = float(np.mean(fills)), float(np.std(fills))
        return float(np.clip(intercept, 0.0, self.capacity_ml)), float(np.hypot(scatter, resolution))


def fill_estimate(
    resonance_hz: np.ndarray, radius_m: float, height_m: float, config: ListenerConfig | None = None
) -> FillEstimate:
    """Causal fill estimate from a recording's `resonance_hz` and its container (see the module docstring).

    At each window: a least-squares line through the per-window fills of the last `fill_windows`
    windows where a resonance was heard (in a run of `min_heard_run`: one loud clatter is no pour; and
    not more than `max_drop_fraction` of the cup below the estimate: liquid does not leave an upright
    cup, so a lower "resonance" is a tone, such as the arm's gear whine after the pour; and between the
    empty and the full cup's modes, `mode_tolerance` either side: another pitch is not this cup's column),
    read at the newest of them plus the context median's lag (a line, not a mean: the fill rises
    through the span, and a mean would lag it); held when no resonance is heard (the pour stopped, the
    cup keeps what it holds). Before any resonance the cup is as it started: empty (0 ml). The std
    combines the line's residual scatter with the grid's resolution at that fill. `FillTracker` gives
    the same window by window.
    """
    return FillTracker(radius_m, height_m, config).update(resonance_hz)


def pour_out_heard(track: ListenedTrack, config: ListenerConfig | None = None) -> np.ndarray:
    """(T,) bool: loud water sound with no cavity resonance (the stream hits the table, not the cup)."""
    config = config or ListenerConfig()
    return (track.level_db >= config.loud_db) & ~track.heard
