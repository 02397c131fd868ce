"""Procedural pouring audio driven by the simulation's physics (docs/simulation.md, "Sound").

Every 50 ms control tick the simulator reports what the stream did (`TickAcoustics`);
`PouringSynth.render` turns that into audio whose category (noise / pour-in / pour-out) is
audible and measurable, because each category comes from a different physical source:

* pour-in, water: stream-impact noise + Minnaert bubbles, filtered by the target cup's air
  column (a pipe closed at the liquid surface): odd-harmonic resonances whose pitch rises as the
  cup fills.
* pour-in, sand: dense short noise grains, no bubbles, through the same air column but with a
  lower Q (grains land on a sand heap that damps the column).
* pour-out: the stream hits the table: a fixed splash band (water) or a bright hiss (sand); there
  is no air column, so nothing rises with the fill.
* always: a quiet room-noise loop plus motor hum and gear whine that grow with joint speed.

`AudioConfig.pour_model="events"` replaces both water sounds: discrete broadband impacts and Minnaert
bubbles at Poisson rates driven by the flow and a slow turbulence (an Ornstein-Uhlenbeck log-rate), over
a faint stream hiss, band-limited as real pours are; in the cup the same events also drive the air
column, at a low mix, so the ridge is visible but weak (as on real pours, `ucmr-audio-realism`); on
the table the same events with no column. Sand keeps the stationary model.

Filter states, bubble tails, grain tails and oscillator phases carry over between ticks, so
consecutive renders join without clicks; one `np.random.Generator` drives everything, so the
same seed and tick sequence give bit-identical audio. Work per tick is a few dozen numpy calls
and no per-sample Python; silent sources cost nothing (no calls, no random draws). On the 2-core
dev VM a 50 ms tick at 48 kHz costs ~0.04 ms with only the motor sounding; pouring water, the
stationary model ~0.06-0.09 ms spilling and ~0.15-0.3 ms filling (the re-tuned resonator and the
bubbles dominate), the events model about twice that spilling (~0.2 ms: impacts, bubbles, hiss and
the band filter per stream) and ~1.2-1.5x filling (~0.4 ms), the ranges from a quiet and a shared,
loaded VM: per-call costs, not samples, set the price, so the code keeps the number of numpy calls down.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, fields

import numpy as np
import scipy.signal
from scipy.signal._sigtools import _linear_filter

from ucmr_policy.constants import DEFAULT_SAMPLE_RATE, MATERIAL_NAMES
from ucmr_policy.physics import air_column_resonances

# Minnaert: f = sqrt(3 gamma P0 / rho) / (2 pi r) with gamma = 1.4, P0 = 101.3 kPa,
# rho = 1000 kg/m^3 gives f * r = 3.28 Hz m; 3.29 is the usual rounded value.
MINNAERT_HZ_M = 3.29
# van den Doel 2005 bubble damping d = 0.13 f + 0.0072 f^1.5 (1/s), viscous + thermal + radiation.
BUBBLE_DAMPING_LINEAR = 0.13
BUBBLE_DAMPING_POWER = 0.0072

CALIBRATION_RATE_HZ = DEFAULT_SAMPLE_RATE  # the levels in AudioConfig were calibrated at this rate
_UNIFORM_TO_UNIT_VARIANCE = math.sqrt(12.0)  # uniform on [-0.5, 0.5) has variance 1/12
_SILENT = 1e-10  # a filter state below this (about -200 dBFS) is treated as rung out
POUR_MODELS = ("stationary", "events")


@dataclass(frozen=True)
class AudioConfig:
    """Every tunable of the synthesiser. Levels are linear RMS at full scale 1.0.

    The pour levels are calibrated so that a `reference_flow_ml_s` stream landing at
    `reference_impact_speed_m_s` gives pour-in and pour-out of similar loudness (as the paper
    reports): roughly -20 dBFS RMS for the stationary model's four pour sounds and -26 dBFS for the
    events model's two water sounds (pour-in within ~2 dB of it from 10 to 90 % full). The events
    model is 6 dB lower for headroom: its samples peak ~26 dB above its RMS, as real pours' do (17-31 dB
    on the dev clips), and at -20 dBFS its impacts would clip (~0.1 % of samples) where a real recording's
    do not. The room noise sits near -60 dBFS and the motor near -50 dBFS at 1 rad/s: noise is far
    quieter than any pour.
    """

    sample_rate: int = DEFAULT_SAMPLE_RATE
    # How water sounds while it pours (`POUR_MODELS`): "stationary" is filtered noise + bubbles through a
    # strong air column; "events" is discrete impacts + bubbles at a turbulent rate, the column weak under them.
    pour_model: str = "events"

    # Background: the "noise" class.
    room_noise_level: float = 1e-3  # RMS, -60 dBFS: a quiet lab
    room_noise_corner_hz: float = 300.0  # rumble is flat below, falls 3 dB/oct (pink) above
    room_noise_loop_s: float = 8.0  # pre-rendered seamless loop: a slice per tick, not a filter
    motor_noise_per_rad_s: float = 3e-3  # RMS of hum + whine per rad/s of joint speed
    motor_hum_hz: float = 100.0  # drive electronics hum, present whenever the joints move
    motor_hum_fraction: float = 0.5  # share of the motor power in the hum (rest: whine)
    motor_whine_base_hz: float = 600.0  # gear-mesh whine pitch as the joints start moving ...
    motor_whine_hz_per_rad_s: float = 400.0  # ... rising with joint speed

    # Loudness of a stream: power grows with flow (more impacts, bubbles, grains per second) and
    # amplitude with impact speed (radiated power ~ kinetic energy flux ~ v^2).
    reference_flow_ml_s: float = 20.0
    reference_impact_speed_m_s: float = 1.5  # a stream falling ~11 cm
    min_impact_speed_m_s: float = 0.3  # a landing stream has fallen a few mm at least
    impact_speed_exponent: float = 1.0

    # Water into the cup.
    water_impact_noise_level: float = 0.045  # broadband stream-impact noise at reference flow
    bubble_level: float = 0.32  # peak amplitude of a bubble at reference speed
    bubbles_per_ml: float = 6.0  # audible bubbles per ml landing in the cup (120/s at 20 ml/s)
    max_bubble_rate_hz: float = 1500.0  # entrainment saturates; also bounds the cost of a tick
    bubble_radius_range_m: tuple[float, float] = (0.6e-3, 3.5e-3)  # 5.5 kHz .. 0.94 kHz
    # Size density ~ r^-alpha: Deane & Stokes (2002) measured alpha ~ 10/3 above ~1 mm under
    # breaking waves, so small bubbles dominate in number.
    bubble_size_exponent: float = 10.0 / 3.0
    # Amplitude ~ r^k. A bubble's energy ~ a^2 / d with d ~ r^-1.35 here; with the size density
    # above, k = 0 makes the bubble layer nearly white, so no bubble bump competes with the air
    # column for the spectral peak (and the resonated level stays flat over the fill).
    bubble_amplitude_exponent: float = 0.0
    bubble_amplitude_spread: tuple[float, float] = (0.5, 1.0)  # random entrainment strength ...
    bubble_amplitude_levels: int = 4  # ... drawn from this many pre-rendered levels
    bubble_chirp: float = 0.1  # xi in f(t) = f0 (1 + xi d t): a rising bubble's pitch creeps up
    bubble_bank_size: int = 48  # radii are drawn from a pre-rendered log-spaced bank
    bubble_tail_level: float = 1e-3  # bubbles are truncated once decayed to -60 dB
    water_resonance_q: tuple[float, ...] = (15.0, 10.0, 7.0)  # Q of air-column modes 1, 3, 5

    # Sand into the cup.
    sand_grain_level: float = 0.038  # grain amplitude scale (exponential) at reference speed
    sand_grains_per_ml: float = 100.0  # audible grain impacts per ml (clusters, not grains)
    grain_duration_range_s: tuple[float, float] = (1e-3, 5e-3)
    sand_resonance_q: tuple[float, ...] = (6.0, 4.0, 3.0)  # weaker shaping than water

    # Out of the cup: the stream hits the table.
    water_splash_level: float = 0.5  # RMS at reference flow
    water_splash_band_hz: tuple[float, float] = (100.0, 1000.0)  # table splash: low and broad
    sand_hiss_level: float = 0.033  # grain amplitude scale (exponential) at reference speed
    sand_hiss_highpass_hz: float = 6000.0  # grains on a hard table: a bright hiss

    # Water, pour_model="events" (module docstring). Rates follow the flow and a slow turbulence: the
    # log of every event rate wanders (Ornstein-Uhlenbeck) with this depth and time constant.
    event_impacts_per_ml: float = 0.6  # broadband impact transients per ml (12/s at 20 ml/s)
    event_impact_level: float = 0.87  # peak of a median impact at reference speed
    event_impact_spread: float = 0.4  # impact peaks are log-normal with this sigma (natural log)
    event_impact_decay_range_s: tuple[float, float] = (0.0015, 0.008)  # e-folding time of an impact
    event_impact_band_hz: tuple[float, float] = (400.0, 4000.0)  # impact noise centres span this
    event_bubble_level: float = 0.435  # peak amplitude of a bubble at reference speed
    event_bed_level: float = 0.104  # continuous stream hiss under the events, RMS at reference flow
    event_turbulence_depth: float = 0.6
    event_turbulence_time_s: float = 0.4
    event_cavity_mix: float = 0.35  # the air column's share: resonated / direct excitation
    # The cup's stream (direct + column) is scaled by this: the column adds power the table's stream lacks,
    # and pour-in and pour-out should be about equally loud (the paper; calibration in the class docstring).
    event_in_cup_gain: float = 0.65
    event_band_hz: tuple[float, float] = (200.0, 900.0)  # first-order band of the events: little below (a
    # splash has no rumble), ~6 dB/octave roll-off above (real pours fall 1-9 dB/octave from 200 Hz to 8 kHz)

    # Mechanics of the synthesiser.
    # The air column is re-tuned this often within a tick. Near full at 20 ml/s f1 moves ~1% per
    # tick while the resonance is f1/Q ~ 7% wide, so two steps are already inaudible.
    resonator_updates_per_tick: int = 2
    gain_ramp_s: float = 0.005  # level changes between ticks are ramped over this (no clicks)
    fill_compensation_hz: float = 1000.0  # resonated power ~ f1: normalise so level tracks flow
    max_resonance_fraction: float = 0.9  # of Nyquist; keeps a tiny cup's modes representable
    room_noise_seed: int = 20_240_611  # the loop is fixed per config; reset picks its offset

    def __post_init__(self) -> None:
        positive = (
            "sample_rate", "room_noise_corner_hz", "room_noise_loop_s", "motor_hum_hz",
            "reference_flow_ml_s", "reference_impact_speed_m_s", "min_impact_speed_m_s",
            "bubbles_per_ml", "max_bubble_rate_hz", "bubble_bank_size", "bubble_tail_level",
            "bubble_amplitude_levels",
            "sand_grains_per_ml", "sand_hiss_highpass_hz", "resonator_updates_per_tick",
            "gain_ramp_s", "fill_compensation_hz", "max_resonance_fraction", "event_turbulence_time_s",

        )  # fmt: skip
        if self.pour_model not in POUR_MODELS:
            raise ValueError(f"AudioConfig.pour_model must be one of {POUR_MODELS}, got {self.pour_model!r}")
        for name in positive:
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"AudioConfig.{name} must be positive and finite, got {value!r}")
        for item in fields(self):
            if item.name.endswith("_exponent") or item.name == "pour_model":
                continue  # exponents may be negative; the model is a name
            value = getattr(self, item.name)
            values = value if isinstance(value, tuple) else (value,)
            if any(not np.isfinite(v) or v < 0 for v in values):
                raise ValueError(f"AudioConfig.{item.name} must be finite and >= 0, got {value!r}")
        if len(self.water_resonance_q) != len(self.sand_resonance_q) or not self.water_resonance_q:
            raise ValueError("AudioConfig.water_resonance_q and sand_resonance_q need one Q per mode")
        if min(self.water_resonance_q + self.sand_resonance_q) <= 0.5:
            raise ValueError("AudioConfig resonance Q values must exceed 0.5 (a resonance)")
        ranges = (
            "bubble_radius_range_m", "bubble_amplitude_spread", "grain_duration_range_s",
            "water_splash_band_hz", "event_impact_decay_range_s", "event_impact_band_hz",
            "event_band_hz",
        )  # fmt: skip
        for name in ranges:
            low, high = getattr(self, name)
            if not 0 < low <= high:
                raise ValueError(f"AudioConfig.{name} must be (low, high) with 0 < low <= high")
        if self.max_resonance_fraction >= 1 or self.motor_hum_fraction > 1:
            raise ValueError("AudioConfig max_resonance_fraction < 1, motor_hum_fraction <= 1")

    @property
    def n_modes(self) -> int:
        return len(self.water_resonance_q)


@dataclass(frozen=True)
class TickAcoustics:
    """What the physics did during one interval (the simulator fills this every 50 ms tick)."""

    duration_s: float  # usually constants.TICK_S
    material: str  # "water" | "sand"
    flow_in_ml_s: float  # stream rate landing inside the target cup
    flow_out_ml_s: float  # stream rate landing on the table (spill)
    impact_speed_m_s: float  # speed of the stream where it lands
    air_column_start_m: float  # target cup air column (rim to liquid surface) at tick start
    air_column_end_m: float  # ... and at tick end (interpolated within the tick)
    cup_radius_m: float  # target cup inner radius
    joint_speed_rad_s: float  # norm of performer joint velocities (motor noise)

    def __post_init__(self) -> None:
        # Checked once here so render() can trust every field (and a bad value names itself).
        if self.material not in MATERIAL_NAMES:
            raise ValueError(f"TickAcoustics.material must be one of {MATERIAL_NAMES}, got {self.material!r}")
        for name in _TICK_NUMBERS:
            value = getattr(self, name)
            if type(value) is float and 0.0 < value < math.inf:  # the common case, checked cheaply
                continue
            if not isinstance(value, (int, float, np.integer, np.floating)) or not math.isfinite(value):
                raise ValueError(f"TickAcoustics.{name} must be a finite number, got {value!r}")
            if value < 0 or (value == 0 and name in _TICK_POSITIVE):
                kind = "positive" if name in _TICK_POSITIVE else ">= 0"
                raise ValueError(f"TickAcoustics.{name} must be {kind}, got {value!r}")


_TICK_NUMBERS = (
    "duration_s", "flow_in_ml_s", "flow_out_ml_s", "impact_speed_m_s", "air_column_start_m",
    "air_column_end_m", "cup_radius_m", "joint_speed_rad_s",
)  # fmt: skip
_TICK_POSITIVE = frozenset({"duration_s", "cup_radius_m"})


def _iir(b: np.ndarray, a: np.ndarray, x: np.ndarray, zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`scipy.signal.lfilter(b, a, x, zi=zi)` for 1-d float64 arrays: the kernel lfilter itself calls.

    lfilter's array-API dispatch costs more than filtering a 50 ms tick (~6 us against ~5 us on the
    dev VM, two or three calls a tick); the arithmetic, and so the output, is the same.
    """
    return _linear_filter(b, a, x, -1, zi)


def _apply_ramp(x: np.ndarray, previous: float, target: float, shape: np.ndarray) -> None:
    """Multiply `x` in place by a gain that slides from `previous` to `target` along `shape` (0 -> 1),
    then holds `target`: level changes between ticks never click."""
    if previous == target:
        x *= target
        return
    m = min(shape.size, x.size)
    x[:m] *= previous + (target - previous) * shape[:m]
    x[m:] *= target


class _EventBank:
    """Pre-rendered waveforms sliced into a tick's buffer, the part that rings past its end carried to the
    next tick: what the bubble and impact banks share."""

    waveforms: list[np.ndarray]

    def reset(self) -> None:
        self._tail = np.zeros(0)

    @property
    def ringing(self) -> bool:
        return self._tail.size > 0

    def _mix(self, n: int, events: list[tuple[int, int, int, float]], gain: float = 1.0) -> np.ndarray:
        """(start, stop, waveform index, scale) events -> this tick's n samples, times `gain` (the tail is
        already scaled); the rest of the buffer becomes the next tick's tail."""
        end = max([self._tail.size, *(stop for _, stop, _, _ in events)])
        buffer = np.zeros(max(end, n))
        if events:
            waveforms = self.waveforms
            for start, stop, index, scale in events:
                buffer[start:stop] += scale * waveforms[index]
            buffer[:end] *= gain  # the rest is silent
        buffer[: self._tail.size] += self._tail
        self._tail = buffer[n:end]
        return buffer[:n]


class _BubbleBank(_EventBank):
    """Minnaert bubbles as damped, slightly rising sinusoids (van den Doel 2005).

    The bank holds pre-rendered waveforms for every (radius, amplitude level); a tick adds its
    Poisson arrivals by slicing (a loop over bubbles, not samples), scales them by the tick's
    gain in one multiply, and keeps the part that rings past the tick end for the next tick.
    Each bubble's onset, radius and level come from one uniform draw each, all in one call: a
    tick has a handful of bubbles, so per-call costs, not samples, dominate.
    """

    def __init__(self, config: AudioConfig) -> None:
        fs = config.sample_rate
        r_min, r_max = config.bubble_radius_range_m
        radii = np.geomspace(r_min, r_max, config.bubble_bank_size)
        f0 = MINNAERT_HZ_M / radii
        damping = BUBBLE_DAMPING_LINEAR * f0 + BUBBLE_DAMPING_POWER * f0**1.5
        lengths = np.ceil(-math.log(config.bubble_tail_level) / damping * fs).astype(int)
        t = np.arange(lengths.max()) / fs
        phase = 2 * np.pi * f0[:, None] * (t + 0.5 * config.bubble_chirp * damping[:, None] * t**2)
        amplitude = (radii / r_max) ** config.bubble_amplitude_exponent
        waveforms = amplitude[:, None] * np.exp(-damping[:, None] * t) * np.sin(phase)
        self._levels = np.linspace(*config.bubble_amplitude_spread, config.bubble_amplitude_levels)
        self.waveforms = [
            level * waveform[:length]
            for waveform, length in zip(waveforms, lengths.tolist(), strict=True)
            for level in self._levels
        ]  # index = radius_index * n_levels + level_index
        self._lengths = np.repeat(lengths, self._levels.size).tolist()
        # Bank radii are log-spaced, so density r^-alpha per unit r is r^(1 - alpha) per entry.
        weights = radii ** (1.0 - config.bubble_size_exponent)
        weights[f0 > config.max_resonance_fraction * fs / 2] = 0.0  # too high for this rate
        self._audible = bool(weights.sum() > 0)
        self._cumulative = (np.cumsum(weights) / max(weights.sum(), 1e-300)).tolist()
        self.reset()

    def render(self, rng: np.random.Generator, n: int, count: int, gain: float) -> np.ndarray | None:
        """`count` bubbles starting uniformly within the tick (Poisson arrivals given the count)."""
        count = count if self._audible else 0
        if count == 0 and not self.ringing:
            return None
        bubbles = []  # (start, stop, waveform index, scale)
        if count:
            onsets, sizes, strengths = rng.random((3, count)).tolist()
            last_radius, n_levels = len(self._cumulative) - 1, self._levels.size
            for onset, size, strength in zip(onsets, sizes, strengths, strict=True):
                radius = min(bisect.bisect_right(self._cumulative, size), last_radius)  # inverse CDF
                index = radius * n_levels + int(strength * n_levels)
                start = int(onset * n)
                bubbles.append((start, start + self._lengths[index], index, 1.0))
        return self._mix(n, bubbles, gain)


class _ImpactBank(_EventBank):
    """Broadband impact transients (a drop or the stream's head hitting the surface): pre-rendered
    exponentially decaying noise bursts, one of `_IMPACT_VARIANTS` per event, each event with its own
    log-normal peak. Like `_BubbleBank`, a tick slices its events into a buffer and carries the tail."""

    def __init__(self, config: AudioConfig) -> None:
        fs = config.sample_rate
        rng = np.random.default_rng(config.room_noise_seed + 1)  # fixed per config, like the room loop
        decays = rng.permutation(np.geomspace(*config.event_impact_decay_range_s, _IMPACT_VARIANTS))
        # Each variant's noise is band-limited around its own centre (an octave and a half wide): a
        # splash is broadband overall but coloured event by event, as the real clips' streaks are.
        low, high = config.event_impact_band_hz
        centres = np.geomspace(low, min(high, 0.3 * fs), _IMPACT_VARIANTS)
        lengths = np.ceil(-math.log(config.bubble_tail_level) * decays * fs).astype(int)
        self.waveforms = []
        for decay, centre, length in zip(decays.tolist(), centres.tolist(), lengths.tolist(), strict=True):
            t = np.arange(length) / fs
            b, a = scipy.signal.butter(1, (centre / 1.7, min(centre * 1.7, 0.45 * fs)), "bandpass", fs=fs)
            burst = scipy.signal.lfilter(b, a, rng.uniform(-1.0, 1.0, length)) * np.exp(-t / decay)
            self.waveforms.append(burst / np.max(np.abs(burst)))
        self._lengths = lengths.tolist()
        self._spread = config.event_impact_spread
        self.reset()

    def render(self, rng: np.random.Generator, n: int, count: int, gain: float) -> np.ndarray | None:
        if count == 0 and not self.ringing:
            return None
        events = []  # (start, stop, waveform index, peak)
        if count:
            draws = rng.random((2, count)).tolist()
            peaks = np.exp(self._spread * rng.standard_normal(count)).tolist()
            for onset, which, peak in zip(*draws, peaks, strict=True):
                index = int(which * _IMPACT_VARIANTS)
                start = int(onset * n)
                events.append((start, start + self._lengths[index], index, peak * gain))
        return self._mix(n, events)


_IMPACT_VARIANTS = 16


class _GrainTrain:
    """Poisson noise grains of random duration (1-5 ms), as an envelope for white noise.

    Independent grains add in power, so the envelope is sqrt(sum of a_i^2 over the grains
    sounding): a cumulative sum of +a^2 at each onset and -a^2 at each offset. Any number of
    overlapping grains costs one bincount; offsets past the tick end carry to the next tick.
    """

    def __init__(self, config: AudioConfig) -> None:
        low, high = config.grain_duration_range_s
        self._duration_range = (max(1, round(low * config.sample_rate)), round(high * config.sample_rate))
        self.reset()

    def reset(self) -> None:
        self._pending_at = np.zeros(0, dtype=np.int64)
        self._pending_step = np.zeros(0)

    @property
    def ringing(self) -> bool:
        return self._pending_at.size > 0

    def envelope(self, rng: np.random.Generator, n: int, count: int, gain: float) -> np.ndarray | None:
        if count == 0 and not self.ringing:
            return None
        starts = rng.integers(0, n, count)
        ends = starts + rng.integers(self._duration_range[0], self._duration_range[1] + 1, count)
        powers = (gain * rng.exponential(1.0, count)) ** 2
        positions = np.concatenate((starts, ends, self._pending_at))
        steps = np.concatenate((powers, -powers, self._pending_step))
        inside = positions < n
        level = -self._pending_step.sum()  # power of the grains still sounding at the tick start
        power = level + np.cumsum(np.bincount(positions[inside], steps[inside], minlength=n))
        self._pending_at = positions[~inside] - n
        self._pending_step = steps[~inside]
        return np.sqrt(np.maximum(power, 0.0))  # the max drops cumsum rounding below zero


class _AirColumnResonator:
    """Cascade of all-pole resonators at the air-column modes, re-tuned within a tick.

    The cascade runs as one all-pole `lfilter` per sub-block. Its state is rebuilt before each
    sub-block from the last outputs (direct-form-I semantics), so changing the coefficients
    never makes a click. Each mode has unity gain at DC (Klatt's cascade formant synthesiser),
    so the first mode gives the dominant peak and the higher odd modes fall off above it.
    """

    def __init__(self, config: AudioConfig) -> None:
        self._fs = config.sample_rate
        self._order = 2 * config.n_modes
        self._max_hz = config.max_resonance_fraction * config.sample_rate / 2  # higher modes dropped
        self._blocks = config.resonator_updates_per_tick
        self.reset()

    def reset(self) -> None:
        self._recent = np.zeros(self._order)  # the last outputs, oldest first

    @property
    def ringing(self) -> bool:
        return max(map(abs, self._recent.tolist())) > _SILENT

    def process(
        self, x: np.ndarray, modes_start_hz: np.ndarray, modes_end_hz: np.ndarray, q: tuple[float, ...]
    ) -> np.ndarray:
        # The coefficients are a dozen scalars: plain Python floats beat numpy calls on them.
        n, order = x.size, self._order
        blocks = min(self._blocks, n)
        periods = list(zip([1.0 / f for f in modes_start_hz.tolist()], [1.0 / f for f in modes_end_hz.tolist()], q))
        y = np.empty(n)
        for block in range(blocks):
            # 1/f_k is linear in the air column length, so interpolating periods is exact for a
            # column that changes linearly during the tick.
            a = self._denominator(periods, (block + 0.5) / blocks)
            # Transposed-direct-form state that continues the past outputs under the new a:
            # zi[k] = -sum_j a[k + 1 + j] y[-1 - j].
            denominator = np.array(a)
            zi = np.convolve(denominator[1:], self._recent)[order - 1 :]
            np.negative(zi, out=zi)
            lo, hi = n * block // blocks, n * (block + 1) // blocks
            y[lo:hi], _ = _iir(np.array([sum(a)]), denominator, x[lo:hi], zi)  # unity gain at DC
            if hi - lo >= order:
                self._recent = y[hi - order : hi].copy()
            else:
                self._recent = np.concatenate((self._recent, y[lo:hi]))[-order:]
        return y

    def _denominator(self, periods: list[tuple[float, float, float]], position: float) -> list[float]:
        """1 + a_1 z^-1 + ... of the cascade `position` (0..1) through the tick, zero-padded to the order.

        The order stays fixed when a mode is dropped, so the filter state keeps its meaning.
        """
        fs = self._fs
        denominator = [1.0]
        for period_start, period_end, mode_q in periods:
            freq = 1.0 / ((1 - position) * period_start + position * period_end)
            if freq > self._max_hz:  # not representable at this sample rate: no pole
                continue
            radius = math.exp(-math.pi * freq / (mode_q * fs))
            b1 = -2.0 * radius * math.cos(2.0 * math.pi * freq / fs)
            b2 = radius * radius
            padded = [0.0, 0.0, *denominator, 0.0, 0.0]  # multiply by (1 + b1 z^-1 + b2 z^-2)
            denominator = [padded[i + 2] + b1 * padded[i + 1] + b2 * padded[i] for i in range(len(denominator) + 2)]
        return denominator + [0.0] * (self._order + 1 - len(denominator))


class _FixedFilter:
    """A time-invariant IIR (the table's splash band, the hiss high-pass) with carried state."""

    def __init__(self, b: np.ndarray, a: np.ndarray) -> None:
        self._b, self._a = b, a
        self.reset()

    def reset(self) -> None:
        self._zi = np.zeros(max(len(self._a), len(self._b)) - 1)

    @property
    def ringing(self) -> bool:
        return max(map(abs, self._zi.tolist())) > _SILENT

    def process(self, x: np.ndarray) -> np.ndarray:
        y, self._zi = _iir(self._b, self._a, x, self._zi)
        return y


def _room_noise_loop(config: AudioConfig) -> np.ndarray:
    """A seamless (circular) loop of pink-above-the-corner room noise at `room_noise_level` RMS."""
    rng = np.random.default_rng(config.room_noise_seed)
    n = round(config.room_noise_loop_s * config.sample_rate)
    freqs = np.fft.rfftfreq(n, 1.0 / config.sample_rate)
    shape = 1.0 / np.sqrt(1.0 + freqs / config.room_noise_corner_hz)
    shape[0] = 0.0  # no DC offset
    spectrum = shape * (rng.standard_normal(freqs.size) + 1j * rng.standard_normal(freqs.size))
    loop = np.fft.irfft(spectrum, n)
    return loop * (config.room_noise_level / np.sqrt(np.mean(loop**2)))


class PouringSynth:
    """Renders one tick of pouring audio at a time, continuing seamlessly from the last tick."""

    def __init__(self, config: AudioConfig, rng: np.random.Generator) -> None:
        self.config = config
        fs = config.sample_rate
        ramp_n = max(1, round(config.gain_ramp_s * fs))
        self._ramp_shape = np.arange(1, ramp_n + 1) / ramp_n
        self._noise_scale = _UNIFORM_TO_UNIT_VARIANCE * math.sqrt(fs / CALIBRATION_RATE_HZ)
        self._room_loop = _room_noise_loop(config)
        self._bubbles = _BubbleBank(config)
        self._grains_in = _GrainTrain(config)
        self._grains_out = _GrainTrain(config)
        self._resonator = _AirColumnResonator(config)
        if config.pour_model == "events":  # in and out of the cup are separate streams of events
            self._impacts_in, self._impacts_out = _ImpactBank(config), _ImpactBank(config)
            self._bubbles_out = _BubbleBank(config)
            band = (min(config.event_band_hz[0], 0.2 * fs), min(config.event_band_hz[1], 0.45 * fs))
            events_band = scipy.signal.butter(1, band, "bandpass", fs=fs)
            self._band_in, self._band_out = _FixedFilter(*events_band), _FixedFilter(*events_band)
        # At low sample rates (the env allows 8 kHz) the table filters move below Nyquist.
        splash_low, splash_high = config.water_splash_band_hz
        splash_band = (min(splash_low, 0.45 * fs), min(splash_high, 0.9 * fs / 2))
        hiss_cutoff = min(config.sand_hiss_highpass_hz, fs / 4)
        self._splash = _FixedFilter(*scipy.signal.butter(2, splash_band, "bandpass", fs=fs))
        self._hiss = _FixedFilter(*scipy.signal.butter(2, hiss_cutoff, "highpass", fs=fs))
        self._hum_step = 2 * np.pi * config.motor_hum_hz / fs
        self._hum_amplitude = math.sqrt(2 * config.motor_hum_fraction)  # unit-RMS tone mix
        self._whine_amplitude = math.sqrt(2 * (1 - config.motor_hum_fraction))
        self._tone_cache = (np.zeros(0, np.float32),) * 4
        self._modes_key, self._modes = None, np.zeros(0)
        self.reset(rng)

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new recording: silent filters, zero gains, new randomness."""
        self._rng = rng
        self._room_position = int(rng.integers(0, self._room_loop.size))
        self._bubbles.reset()
        self._grains_in.reset()
        self._grains_out.reset()
        self._resonator.reset()
        self._splash.reset()
        self._hiss.reset()
        self._hum_phase = 0.0
        self._whine_phase = 0.0
        self._joint_speed = 0.0
        self._impact_noise_gain = 0.0
        self._splash_gain = 0.0
        self._bed_in_gain = self._bed_out_gain = 0.0
        self._turbulence = 0.0  # log rate multiplier of the events model
        if self.config.pour_model == "events":
            self._impacts_in.reset()
            self._impacts_out.reset()
            self._bubbles_out.reset()
            self._band_in.reset()
            self._band_out.reset()

    def render(self, tick: TickAcoustics) -> np.ndarray:
        """Audio for one tick: float32, round(duration_s * sample_rate) samples, |x| <= 1."""
        n = round(tick.duration_s * self.config.sample_rate)
        out = self._room_noise(n)
        if n == 0:
            return out.astype(np.float32)
        self._add_motor(out, tick.joint_speed_rad_s)
        if self.config.pour_model == "events" and tick.material == "water":
            self._add_water_events(out, tick)
        else:
            self._add_pour_in(out, tick)
            self._add_pour_out(out, tick)
        np.minimum(out, 1.0, out=out)  # clip, without np.clip's Python-level dispatch
        np.maximum(out, -1.0, out=out)
        return out.astype(np.float32)

    # -- sources -------------------------------------------------------------------------------

    def _white(self, n: int) -> np.ndarray:
        """Uniform noise (3x cheaper than Gaussian, and Gaussian once filtered).

        Unit variance at 48 kHz; at other rates the variance scales with the rate so the power
        spectral density, and with it the level of every filtered noise, stays the same.
        """
        x = self._rng.random(n)
        x -= 0.5
        x *= self._noise_scale
        return x

    def _room_noise(self, n: int) -> np.ndarray:
        loop = self._room_loop
        start = self._room_position
        self._room_position = (start + n) % loop.size
        if start + n <= loop.size:
            return loop[start : start + n].copy()
        return np.take(loop, np.arange(start, start + n), mode="wrap")

    def _add_motor(self, out: np.ndarray, joint_speed: float) -> None:
        """Hum at a fixed pitch plus gear whine whose pitch follows the joint speed.

        Both are proportional to speed, and phases carry over, so the tones never click. A speed
        change is ramped over `gain_ramp_s` like every gain here; the whine's pitch glides along.
        Along the ramp `r` the speed is s_prev + (s - s_prev) r, so the level and the whine's
        phase are the steady ones plus (s_prev - s) times a fixed curve: (1 - r) for the level, its
        running sum for the phase (precomputed per tick length). The sines run in float32 (10x
        faster; phases stay below a few hundred rad within a tick: error < 1e-4 rad).
        """
        config = self.config
        n = out.size
        previous, self._joint_speed = self._joint_speed, joint_speed
        if joint_speed == 0 and previous == 0:  # speeds are >= 0: silent all tick
            return
        steps, hum_advance, ramp_rest, ramp_lag = self._tone_tables(n)
        tones = hum_advance + np.float32(self._hum_phase)
        np.sin(tones, out=tones)
        self._hum_phase = (self._hum_phase + n * self._hum_step) % (2 * np.pi)

        to_step = 2 * np.pi / config.sample_rate
        step_now = to_step * (config.motor_whine_base_hz + config.motor_whine_hz_per_rad_s * joint_speed)
        step_lag = to_step * config.motor_whine_hz_per_rad_s * (previous - joint_speed)  # times ramp_lag
        whine = steps * np.float32(step_now)
        if step_lag:
            whine += np.float32(step_lag) * ramp_lag
        whine += np.float32(self._whine_phase)
        self._whine_phase = (self._whine_phase + n * step_now + step_lag * float(ramp_lag[-1])) % (2 * np.pi)
        np.sin(whine, out=whine)
        # level * (hum_amplitude sin(hum) + whine_amplitude sin(whine)), hum_amplitude in the level
        if self._whine_amplitude != self._hum_amplitude:
            whine *= np.float32(self._whine_amplitude / self._hum_amplitude)
        tones += whine
        level = config.motor_noise_per_rad_s * self._hum_amplitude
        if previous == joint_speed:
            tones *= np.float32(level * joint_speed)
        else:
            envelope = np.float32(level * (previous - joint_speed)) * ramp_rest
            envelope += np.float32(level * joint_speed)
            tones *= envelope
        out += tones

    def _tone_tables(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Float32 curves of one tick, cached per tick length: sample numbers 1..n, the hum's phase
        at each, what is left of a gain ramp (1 - r, then 0) and its running sum."""
        if self._tone_cache[0].size != n:
            steps = np.arange(1, n + 1, dtype=np.float32)
            rest = np.zeros(n)
            m = min(self._ramp_shape.size, n)
            rest[:m] = 1.0 - self._ramp_shape[:m]
            self._tone_cache = (
                steps,
                steps * np.float32(self._hum_step),
                rest.astype(np.float32),
                np.cumsum(rest).astype(np.float32),
            )
        return self._tone_cache

    def _speed_gain(self, tick: TickAcoustics) -> float:
        config = self.config
        speed = max(tick.impact_speed_m_s, config.min_impact_speed_m_s)
        return (speed / config.reference_impact_speed_m_s) ** config.impact_speed_exponent

    def _add_pour_in(self, out: np.ndarray, tick: TickAcoustics) -> None:
        """Impact noise + bubbles (water) or grains (sand), resonated by the cup's air column."""
        config, rng, n = self.config, self._rng, out.size
        flow = tick.flow_in_ml_s
        if flow == 0 and not (
            self._impact_noise_gain > 0 or self._bubbles.ringing or self._grains_in.ringing or self._resonator.ringing
        ):
            return  # nothing lands in the cup and nothing rings: silence, and no random draws
        water = tick.material == "water"
        modes_start = self._air_column_modes(tick.air_column_start_m, tick.cup_radius_m)
        modes_end = self._air_column_modes(tick.air_column_end_m, tick.cup_radius_m)
        # Resonated power grows with f1 (bandwidth f1/Q at constant peak gain): normalise it out
        # so that loudness follows the flow, not the fill.
        fill_gain = math.sqrt(2 * config.fill_compensation_hz / (modes_start[0] + modes_end[0]))
        gain = self._speed_gain(tick) * fill_gain

        excitation = None
        noise_gain = config.water_impact_noise_level * math.sqrt(flow / config.reference_flow_ml_s)
        noise_gain = noise_gain * gain if water else 0.0
        if noise_gain > 0 or self._impact_noise_gain > 0:
            excitation = self._white(n)
            _apply_ramp(excitation, self._impact_noise_gain, noise_gain, self._ramp_shape)
        self._impact_noise_gain = noise_gain

        bubble_rate = min(config.bubbles_per_ml * flow, config.max_bubble_rate_hz) if water else 0.0
        count = int(rng.poisson(bubble_rate * tick.duration_s)) if bubble_rate > 0 else 0
        bubbles = self._bubbles.render(rng, n, count, config.bubble_level * gain)
        if bubbles is not None:
            if excitation is None:
                excitation = bubbles
            else:
                excitation += bubbles

        grain_rate = 0.0 if water else config.sand_grains_per_ml * flow
        count = int(rng.poisson(grain_rate * tick.duration_s)) if grain_rate > 0 else 0
        envelope = self._grains_in.envelope(rng, n, count, config.sand_grain_level * gain)
        if envelope is not None:
            grains = self._white(n)
            grains *= envelope
            if excitation is None:
                excitation = grains
            else:
                excitation += grains

        if excitation is None:
            if not self._resonator.ringing:
                return
            excitation = np.zeros(n)
        q = config.water_resonance_q if water else config.sand_resonance_q
        out += self._resonator.process(excitation, modes_start, modes_end, q)

    def _turbulent_rate(self, duration_s: float) -> float:
        """This tick's multiplier of the event rates: exp of an Ornstein-Uhlenbeck process (unit mean).

        One normal draw per pouring tick; the stationary std of the log is `event_turbulence_depth`.
        """
        config = self.config
        rho = math.exp(-duration_s / config.event_turbulence_time_s)
        depth = config.event_turbulence_depth
        self._turbulence = rho * self._turbulence + math.sqrt(1 - rho * rho) * depth * float(
            self._rng.standard_normal()
        )
        return math.exp(self._turbulence - 0.5 * depth * depth)

    def _water_events(
        self, n: int, tick: TickAcoustics, flow: float, rate_gain: float, impacts: _ImpactBank,
        bubbles: _BubbleBank, bed_gain_attr: str,
    ) -> np.ndarray | None:  # fmt: skip
        """Impacts + bubbles + a faint bed of stream hiss for one stream (in the cup or on the table)."""
        config, rng = self.config, self._rng
        gain = self._speed_gain(tick)
        rate = flow * rate_gain * tick.duration_s
        count = int(rng.poisson(config.event_impacts_per_ml * rate)) if rate > 0 else 0
        excitation = impacts.render(rng, n, count, config.event_impact_level * gain)
        bubble_mean = min(config.bubbles_per_ml * rate, config.max_bubble_rate_hz * tick.duration_s)
        count = int(rng.poisson(bubble_mean)) if rate > 0 else 0
        layer = bubbles.render(rng, n, count, config.event_bubble_level * gain)
        if layer is not None:
            excitation = layer if excitation is None else excitation + layer
        previous = getattr(self, bed_gain_attr)
        bed_gain = config.event_bed_level * math.sqrt(flow * rate_gain / config.reference_flow_ml_s) * gain
        setattr(self, bed_gain_attr, bed_gain)
        if bed_gain > 0 or previous > 0:
            bed = self._white(n)
            _apply_ramp(bed, previous, bed_gain, self._ramp_shape)
            excitation = bed if excitation is None else excitation + bed
        return excitation

    def _add_water_events(self, out: np.ndarray, tick: TickAcoustics) -> None:
        """pour_model="events": each stream is discrete impacts and bubbles at a turbulent rate that
        follows its flow; in the cup the same excitation also drives the air column, weakly
        (`event_cavity_mix`), so the column colours the sound without dominating it; on the table
        there is no column."""
        n, flow_in, flow_out = out.size, tick.flow_in_ml_s, tick.flow_out_ml_s
        rate_gain = self._turbulent_rate(tick.duration_s) if flow_in > 0 or flow_out > 0 else 1.0
        direct = None
        if flow_in > 0 or self._impacts_in.ringing or self._bubbles.ringing or self._bed_in_gain > 0:
            direct = self._water_events(n, tick, flow_in, rate_gain, self._impacts_in, self._bubbles, "_bed_in_gain")
        if direct is not None or self._band_in.ringing:
            direct = self._band_in.process(np.zeros(n) if direct is None else direct)
        if direct is not None or self._resonator.ringing:
            modes_start = self._air_column_modes(tick.air_column_start_m, tick.cup_radius_m)
            modes_end = self._air_column_modes(tick.air_column_end_m, tick.cup_radius_m)
            fill_gain = math.sqrt(2 * self.config.fill_compensation_hz / (modes_start[0] + modes_end[0]))
            excitation = np.zeros(n) if direct is None else direct
            column = self._resonator.process(excitation, modes_start, modes_end, self.config.water_resonance_q)
            column *= self.config.event_cavity_mix * fill_gain
            if direct is not None:
                column += direct
            column *= self.config.event_in_cup_gain
            out += column
        if flow_out > 0 or self._impacts_out.ringing or self._bubbles_out.ringing or self._bed_out_gain > 0:
            splash = self._water_events(
                n, tick, flow_out, rate_gain, self._impacts_out, self._bubbles_out, "_bed_out_gain"
            )
        else:
            splash = None
        if splash is not None or self._band_out.ringing:
            out += self._band_out.process(np.zeros(n) if splash is None else splash)

    def _air_column_modes(self, air_column_m: float, cup_radius_m: float) -> np.ndarray:
        """`air_column_resonances`, reusing the last result: a tick's column starts where the last one ended."""
        key = (air_column_m, cup_radius_m)
        if key != self._modes_key:
            self._modes_key, self._modes = key, air_column_resonances(air_column_m, cup_radius_m, self.config.n_modes)
        return self._modes

    def _add_pour_out(self, out: np.ndarray, tick: TickAcoustics) -> None:
        """Stream on the table: a fixed splash band (water) or hiss (sand); no air column."""
        config, n = self.config, out.size
        flow = tick.flow_out_ml_s
        if flow == 0 and not (
            self._splash_gain > 0 or self._splash.ringing or self._grains_out.ringing or self._hiss.ringing
        ):
            return  # nothing lands on the table and nothing rings: silence, and no random draws
        gain = self._speed_gain(tick)
        water = tick.material == "water"

        splash_gain = config.water_splash_level * math.sqrt(flow / config.reference_flow_ml_s)
        splash_gain = splash_gain * gain if water else 0.0
        if splash_gain > 0 or self._splash_gain > 0:
            splash = self._white(n)
            _apply_ramp(splash, self._splash_gain, splash_gain, self._ramp_shape)
            out += self._splash.process(splash)
        elif self._splash.ringing:
            out += self._splash.process(np.zeros(n))
        self._splash_gain = splash_gain

        grain_rate = 0.0 if water else config.sand_grains_per_ml * flow
        count = int(self._rng.poisson(grain_rate * tick.duration_s)) if grain_rate > 0 else 0
        envelope = self._grains_out.envelope(self._rng, n, count, config.sand_hiss_level * gain)
        if envelope is not None:
            out += self._hiss.process(self._white(n) * envelope)
        elif self._hiss.ringing:
            out += self._hiss.process(np.zeros(n))
