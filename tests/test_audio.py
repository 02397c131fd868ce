"""Behaviour of the pouring audio: physics shows up in the signal, and the features see it.

Each test measures the rendered audio (the listener's resonance, Welch PSD, centroid, RMS, formants)
rather than internals, so a synthesiser that merely ran without error would still fail. Water sounds
come from the default pour model ("events") unless a test names the property of one model.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.signal

from ucmr_policy import physics
from ucmr_policy.audio.formants import (
    FORMANT_FEATURE_NAMES,
    MISSING_BANDWIDTH_HZ,
    MISSING_FORMANT_HZ,
    SILENCE_DB,
    formant_features,
    formant_features_batch,
)
from ucmr_policy.audio.labels import label_from_flows
from ucmr_policy.audio.listener import listen, pour_out_heard
from ucmr_policy.audio.synthesis import POUR_MODELS, AudioConfig, PouringSynth, TickAcoustics
from ucmr_policy.constants import MATERIAL_NAMES, NOISE, POUR_IN, POUR_OUT, TICK_S, window_samples

FS = AudioConfig().sample_rate
TICK_N = window_samples(FS)
CUP_RADIUS_M = 0.035
CUP_VOLUME_ML = 200.0
CUP_HEIGHT_M = CUP_VOLUME_ML / physics.ML_PER_M3 / (np.pi * CUP_RADIUS_M**2)  # 5.2 cm
POUR_FLOW_ML_S = 20.0
MATERIALS = MATERIAL_NAMES
SPEED_OF_SOUND_M_S = 343.0  # air at 20 degC
FLOWS_BY_LABEL = {NOISE: (0.0, 0.0), POUR_IN: (POUR_FLOW_ML_S, 0.0), POUR_OUT: (0.0, POUR_FLOW_ML_S)}
STATIONARY = AudioConfig(pour_model="stationary")


def air_column_at(fill: float) -> float:
    return physics.air_column_m(fill * CUP_VOLUME_ML, CUP_RADIUS_M, CUP_HEIGHT_M)


def first_resonance_hz(fill: float) -> float:
    """Quarter-wave pipe, closed at the liquid and open at the rim: c / (4 (L + 0.6 a)).

    Written out here, not taken from `physics.air_column_resonances` (which tunes the synthesiser),
    so the pitch tests below check the synthesiser against the acoustics rather than against itself.
    """
    air_column = CUP_HEIGHT_M - fill * CUP_VOLUME_ML / physics.ML_PER_M3 / (np.pi * CUP_RADIUS_M**2)
    return SPEED_OF_SOUND_M_S / (4.0 * (air_column + 0.6 * CUP_RADIUS_M))


def make_tick(
    material: str = "water",
    flow_in: float = 0.0,
    flow_out: float = 0.0,
    fill: float = 0.5,
    *,
    fill_end: float | None = None,
    impact_speed: float = 1.5,
    joint_speed: float = 0.5,
) -> TickAcoustics:
    return TickAcoustics(
        duration_s=TICK_S,
        material=material,
        flow_in_ml_s=flow_in,
        flow_out_ml_s=flow_out,
        impact_speed_m_s=impact_speed,
        air_column_start_m=air_column_at(fill),
        air_column_end_m=air_column_at(fill if fill_end is None else fill_end),
        cup_radius_m=CUP_RADIUS_M,
        joint_speed_rad_s=joint_speed,
    )


def label_tick(material: str, label: int, fill: float = 0.5, **kwargs) -> TickAcoustics:
    flow_in, flow_out = FLOWS_BY_LABEL[label]
    assert label_from_flows(flow_in, flow_out) == label
    return make_tick(material, flow_in, flow_out, fill, **kwargs)


def render(ticks, seed: int = 0, config: AudioConfig | None = None) -> np.ndarray:
    synth = PouringSynth(config or AudioConfig(), np.random.default_rng(seed))
    return np.concatenate([synth.render(tick) for tick in ticks])


def render_steady(
    tick: TickAcoustics, n_ticks: int = 20, seed: int = 0, config: AudioConfig | None = None
) -> np.ndarray:
    """A steady sound, without the first tick (where levels ramp up from silence)."""
    return render([tick] * n_ticks, seed, config)[TICK_N:].astype(np.float64)


QUIET_TICKS = 10  # a listened render starts with this much room noise: the listener's floor


def listened(tick: TickAcoustics, n_ticks: int = 40, seed: int = 0, config: AudioConfig | None = None):
    """The listener's track of a steady sound after `QUIET_TICKS` of room noise (its level floor), without
    the first sounding tick (ramp-up): what a robot's microphone pipeline would hear."""
    quiet = dataclasses.replace(tick, flow_in_ml_s=0.0, flow_out_ml_s=0.0)
    windows = render([quiet] * QUIET_TICKS + [tick] * n_ticks, seed, config).reshape(-1, TICK_N)
    track = listen(windows, FS)
    return dataclasses.replace(track, **{k: v[QUIET_TICKS + 1 :] for k, v in dataclasses.asdict(track).items()})


def welch_peak_hz(x: np.ndarray, low: float = 500.0, high: float = 5000.0) -> float:
    freqs, psd = scipy.signal.welch(x, FS, nperseg=4096)
    band = (freqs >= low) & (freqs <= high)
    return float(freqs[band][np.argmax(psd[band])])


def centroid_hz(x: np.ndarray) -> float:
    freqs, psd = scipy.signal.welch(x, FS, nperseg=4096)
    return float(np.sum(freqs * psd) / np.sum(psd))


def rms_db(x: np.ndarray) -> float:
    return float(10 * np.log10(np.mean(np.square(x, dtype=np.float64))))


# -- synthesis: physics in the signal ------------------------------------------------------------


@pytest.mark.parametrize("material", MATERIALS)
def test_pour_in_pitch_rises_as_the_cup_fills(material):
    """As a listener hears it: the median of `listen`'s resonance_hz over the windows of a steady pour where
    it hears one, which must be at least a third of them (sand's damped column, Q 3-6, is heard in about
    half the windows near full; water's in most).

    Not the raw spectrum's peak: the events model's impacts and bubbles peak in their own band on purpose
    (real pours do), with the column weak under them; the listener pulls the column's ridge out.
    """
    fills = (0.1, 0.5, 0.9)
    pitches = []
    for fill in fills:
        track = listened(label_tick(material, POUR_IN, fill))
        assert track.heard.mean() > 1 / 3, (material, fill, track.heard.mean())
        pitches.append(float(np.median(track.resonance_hz[track.heard])))
    assert pitches[0] < pitches[1] < pitches[2], pitches
    for fill, pitch in zip(fills, pitches, strict=True):
        expected = first_resonance_hz(fill)
        assert abs(pitch / expected - 1) < 0.15, (material, fill, pitch, expected)


@pytest.mark.parametrize("material", MATERIALS)
def test_stationary_pour_in_spectrum_peaks_at_the_air_column(material):
    """The stationary model's property (its column dominates the spectrum): the raw Welch peak is the
    first mode. The events model's is not, by design (`test_pour_in_pitch_rises_as_the_cup_fills`)."""
    fills = (0.1, 0.5, 0.9)
    peaks = [welch_peak_hz(render_steady(label_tick(material, POUR_IN, fill), config=STATIONARY)) for fill in fills]
    assert peaks[0] < peaks[1] < peaks[2], peaks
    for fill, peak in zip(fills, peaks, strict=True):
        expected = first_resonance_hz(fill)
        assert abs(peak / expected - 1) < 0.15, (material, fill, peak, expected)


def test_first_resonance_matches_the_documented_values():
    """docs/simulation.md (Sound): 1.18 kHz empty and 3.27 kHz at 90 % for the 200 ml cup.

    The synthesiser's own resonance function must agree with the quarter-wave formula above, and
    its odd modes must sit at 1 : 3 : 5.
    """
    assert first_resonance_hz(0.0) == pytest.approx(1180, rel=0.02)
    assert first_resonance_hz(0.1) == pytest.approx(1270, rel=0.02)
    assert first_resonance_hz(0.9) == pytest.approx(3270, rel=0.02)
    for fill in (0.0, 0.5, 0.9):
        modes = physics.air_column_resonances(air_column_at(fill), CUP_RADIUS_M, 3)
        np.testing.assert_allclose(modes, first_resonance_hz(fill) * np.array([1.0, 3.0, 5.0]), rtol=1e-9)


@pytest.mark.parametrize("material", MATERIALS)
def test_noise_is_far_quieter_than_either_pour(material):
    level = {
        label: rms_db(render_steady(label_tick(material, label, joint_speed=1.0)))
        for label in (NOISE, POUR_IN, POUR_OUT)
    }
    assert level[NOISE] < min(level[POUR_IN], level[POUR_OUT]) - 10, level
    # Pour-in and pour-out are told apart by spectrum, not loudness (paper §4.5).
    assert abs(level[POUR_IN] - level[POUR_OUT]) < 6, level


@pytest.mark.parametrize("fill", (0.1, 0.5, 0.9))
def test_stationary_water_splash_on_the_table_is_duller_than_pour_in(fill):
    """The stationary model's property: its table splash is a fixed low band, its pour-in is noise through
    the air column. The events model makes both streams of the same impacts and bubbles (as a real stream
    is the same water wherever it lands), so what tells them apart is the column alone: the test below."""
    pour_in = centroid_hz(render_steady(label_tick("water", POUR_IN, fill), config=STATIONARY))
    pour_out = centroid_hz(render_steady(label_tick("water", POUR_OUT, fill), config=STATIONARY))
    assert pour_out < 0.7 * pour_in, (pour_in, pour_out)


@pytest.mark.parametrize("pour_model", POUR_MODELS)
@pytest.mark.parametrize("fill", (0.1, 0.5, 0.9))
def test_water_on_the_table_has_no_cavity_resonance_a_listener_hears(pour_model, fill):
    """Pour-in: the listener hears the cup's resonance in most windows; pour-out (the same stream on the
    table): in almost none, and calls it pour-out (loud water with no resonance)."""
    config = AudioConfig(pour_model=pour_model)
    into = listened(label_tick("water", POUR_IN, fill), config=config)
    onto_table = listened(label_tick("water", POUR_OUT, fill), config=config)
    assert into.heard.mean() > 0.5, (into.heard.mean(), fill)
    assert onto_table.heard.mean() < 0.1 and pour_out_heard(onto_table).mean() > 0.9, (onto_table.heard.mean(), fill)


@pytest.mark.parametrize("fill", (0.1, 0.5, 0.9))
def test_sand_hiss_on_the_table_is_brighter_than_pour_in(fill):
    pour_in = centroid_hz(render_steady(label_tick("sand", POUR_IN, fill)))
    pour_out = centroid_hz(render_steady(label_tick("sand", POUR_OUT, fill)))
    assert pour_out > 2.0 * pour_in, (pour_in, pour_out)


@pytest.mark.parametrize("material", MATERIALS)
def test_pour_out_has_no_air_column_resonance(material):
    # The stream misses the cup, so the cup's fill must not change a single sample.
    empty = render([label_tick(material, POUR_OUT, 0.05)] * 10, seed=3)
    full = render([label_tick(material, POUR_OUT, 0.95)] * 10, seed=3)
    np.testing.assert_array_equal(empty, full)


@pytest.mark.parametrize("material", MATERIALS)
@pytest.mark.parametrize("label", (POUR_IN, POUR_OUT))
def test_loudness_grows_with_flow_rate(material, label):
    levels = []
    for flow in (5.0, 20.0, 60.0):
        flow_in, flow_out = (flow, 0.0) if label == POUR_IN else (0.0, flow)
        # 20 s per flow (4 seeds x 5 s): at 5 ml/s only 3 impacts a second land, each of log-normal strength,
        # and the events' turbulent rate wanders over 0.4 s, so a few seconds' level is noisy.
        tick = make_tick(material, flow_in, flow_out)
        power = np.mean([np.mean(render_steady(tick, n_ticks=100, seed=seed) ** 2) for seed in range(4)])
        levels.append(float(10 * np.log10(power)))
    # Power ~ flow: +6.0 dB from 5 to 20 ml/s and +4.8 dB from 20 to 60 ml/s (measured over 8 groups of 4
    # seeds: water 5.1-8.4 and 4.2-5.6, sand 5.9-6.3 and 4.6-4.8).
    assert 3.0 < levels[1] - levels[0] < 9.0, levels
    assert 2.5 < levels[2] - levels[1] < 7.5, levels


@pytest.mark.parametrize("material", MATERIALS)
def test_loudness_grows_with_impact_speed(material):
    slow = rms_db(render_steady(make_tick(material, POUR_FLOW_ML_S, impact_speed=0.8)))
    fast = rms_db(render_steady(make_tick(material, POUR_FLOW_ML_S, impact_speed=2.5)))
    assert fast > slow + 6, (slow, fast)


def _episode(material: str) -> list[TickAcoustics]:
    """Idle, filling at a changing rate, spilling, idle: every source switches on and off."""
    ticks = [make_tick(material, joint_speed=0.2 * i) for i in range(4)]
    fill = 0.1
    for i in range(24):
        flow = 10.0 + 2.0 * i
        next_fill = fill + flow * TICK_S / CUP_VOLUME_ML
        ticks.append(make_tick(material, flow, 0.0, fill, fill_end=next_fill, joint_speed=0.6))
        fill = next_fill
    ticks += [make_tick(material, 0.0, 15.0, fill, joint_speed=0.4) for _ in range(6)]
    ticks += [make_tick(material, fill=fill, joint_speed=0.0) for _ in range(4)]
    return ticks


@pytest.mark.parametrize("material", MATERIALS)
def test_same_seed_gives_identical_audio_and_another_seed_does_not(material):
    ticks = _episode(material)
    first = render(ticks, seed=7)
    np.testing.assert_array_equal(first, render(ticks, seed=7))
    assert not np.array_equal(first, render(ticks, seed=8))
    synth = PouringSynth(AudioConfig(), np.random.default_rng(99))
    for tick in ticks[:10]:
        synth.render(tick)
    synth.reset(np.random.default_rng(7))  # reset clears every state
    np.testing.assert_array_equal(first, np.concatenate([synth.render(tick) for tick in ticks]))


def _boundary_jump_ratio(x: np.ndarray) -> float:
    """Mean |step| across tick boundaries over the mean |step| within ticks."""
    steps = np.abs(np.diff(x.astype(np.float64)))
    at_boundary = np.zeros(steps.size, dtype=bool)
    at_boundary[TICK_N - 1 :: TICK_N] = True
    return float(steps[at_boundary].mean() / steps[~at_boundary].mean())


@pytest.mark.parametrize("material", MATERIALS)
def test_no_clicks_at_tick_boundaries(material):
    # Filling from 5% to 95% over 120 ticks: the air column is re-tuned at every boundary. Steps
    # are heavy-tailed (bubbles), so many boundaries keep the mean ratio near 1 (0.8-1.3 measured).
    fills = np.linspace(0.05, 0.95, 121)
    ticks = [
        make_tick(material, 20.0, 0.0, start, fill_end=end) for start, end in zip(fills[:-1], fills[1:], strict=True)
    ]
    joined = render(ticks)
    assert _boundary_jump_ratio(joined) < 2.0
    # The check has teeth: a synthesiser that loses its state every tick clicks (2.9-3.9).
    synth = PouringSynth(AudioConfig(), np.random.default_rng(0))
    forgetful = []
    for i, tick in enumerate(ticks):
        synth.reset(np.random.default_rng(i))
        forgetful.append(synth.render(tick))
    assert _boundary_jump_ratio(np.concatenate(forgetful)) > 2.0


def _boundary_curvature_ratio(x: np.ndarray) -> float:
    """Largest |second difference| touching a tick boundary over the largest one within ticks.

    A tone that continues across the boundary is one sinusoid there too, so the ratio stays near 1
    or below; a phase jump breaks the slope and spikes the second difference at the boundary.
    """
    curvature = np.abs(np.diff(x.astype(np.float64), 2))
    centre = np.arange(1, x.size - 1)  # curvature[i] is centred on sample i + 1
    at_boundary = (centre % TICK_N == 0) | (centre % TICK_N == TICK_N - 1)
    return float(curvature[at_boundary].max() / curvature[~at_boundary].max())


@pytest.mark.parametrize(
    ("config_changes", "joint_speed"),
    [
        ({}, 0.37),  # whine 748 Hz: 37.4 cycles per tick (the 100 Hz hum fits 5 whole cycles)
        ({"motor_hum_hz": 130.0, "motor_hum_fraction": 1.0}, 1.0),  # hum alone, 6.5 cycles per tick
    ],
    ids=["whine", "hum"],
)
def test_motor_tones_continue_in_phase_across_ticks(config_changes, joint_speed):
    """No slope break at tick boundaries, and a synthesiser that restarts its tones every tick has one.

    The tones are chosen not to fit whole cycles in a tick (at 1 rad/s both do, and a restart would
    go unheard). The negative control zeroes the oscillator phases after every tick.
    """
    config = dataclasses.replace(AudioConfig(), room_noise_level=0.0, **config_changes)
    ticks = [make_tick(joint_speed=joint_speed)] * 12

    def rendered(restart_phases: bool) -> np.ndarray:
        synth = PouringSynth(config, np.random.default_rng(0))
        chunks = []
        for tick in ticks:
            chunks.append(synth.render(tick))
            if restart_phases:
                synth._hum_phase = synth._whine_phase = 0.0
        return np.concatenate(chunks)[TICK_N:]  # the first tick ramps up from silence

    x = rendered(restart_phases=False)
    assert np.max(np.abs(x)) > 0  # the motor is audible at all
    assert _boundary_curvature_ratio(x) < 1.1
    assert _boundary_curvature_ratio(rendered(restart_phases=True)) > 1.1  # the check has teeth


@pytest.mark.parametrize("duration", (TICK_S, 0.0333, 0.2, 1e-3, 1e-6))
def test_render_contract(duration):
    """The length is the contract under test; even an absurd 5 l/s pour at 20 m/s stays finite.

    dtype and |x| <= 1 are true by construction (`render` clips and casts last); they guard against
    a later stage added after the clip.
    """
    synth = PouringSynth(AudioConfig(), np.random.default_rng(0))
    tick = dataclasses.replace(make_tick("water", 5000.0, 5000.0, impact_speed=20.0), duration_s=duration)
    out = synth.render(tick)
    assert out.dtype == np.float32
    assert out.shape == (round(duration * FS),)
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= 1.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("duration_s", 0.0),
        ("duration_s", -TICK_S),
        ("material", "honey"),
        ("flow_in_ml_s", -1.0),
        ("flow_out_ml_s", float("nan")),
        ("impact_speed_m_s", float("inf")),
        ("air_column_start_m", -0.01),
        ("cup_radius_m", 0.0),
        ("joint_speed_rad_s", float("nan")),
    ],
)
def test_bad_tick_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(make_tick(), **{field: value})


@pytest.mark.parametrize(
    ("field", "value"),
    [("sample_rate", 0), ("room_noise_level", -1.0), ("water_resonance_q", (15.0, 10.0))],
)
def test_bad_config_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(AudioConfig(), **{field: value})


# -- formants ------------------------------------------------------------------------------------


def _noise_through_resonators(seed: int, formants_hz=(700.0, 1800.0, 3000.0), bandwidths_hz=(80.0, 120.0, 160.0)):
    """White noise through parallel two-pole resonators (a 50 ms window after settling)."""
    excitation = np.random.default_rng(seed).standard_normal(3 * TICK_N)
    out = np.zeros_like(excitation)
    for freq, bandwidth in zip(formants_hz, bandwidths_hz, strict=True):
        radius = np.exp(-np.pi * bandwidth / FS)
        a = [1.0, -2 * radius * np.cos(2 * np.pi * freq / FS), radius**2]
        out += scipy.signal.lfilter([1 - radius], a, excitation)
    return out[-TICK_N:]


def test_feature_vector_layout():
    assert FORMANT_FEATURE_NAMES == (
        "f1",
        "f2",
        "f3",
        "f4",
        "b1",
        "b2",
        "b3",
        "b4",
        "energy_db",
        "centroid_hz",
    )
    features = formant_features(_noise_through_resonators(0), FS)
    assert features.dtype == np.float32 and features.shape == (len(FORMANT_FEATURE_NAMES),)


@pytest.mark.parametrize("seed", range(8))
def test_formants_of_known_resonators(seed):
    features = formant_features(_noise_through_resonators(seed), FS)
    np.testing.assert_allclose(features[:3], (700.0, 1800.0, 3000.0), rtol=0.10)


@pytest.mark.parametrize(
    "window",
    [
        np.zeros(TICK_N),
        np.zeros(1),
        1e-9 * np.random.default_rng(0).standard_normal(TICK_N),
        np.full(TICK_N, 0.3),
    ],
    ids=["zeros", "one-zero", "near-silence", "dc"],
)
def test_formants_are_defined_on_silence(window):
    features = formant_features(window, FS)
    assert features.shape == (len(FORMANT_FEATURE_NAMES),)
    assert np.all(np.isfinite(features))


def test_all_zero_window_has_no_formants():
    features = dict(zip(FORMANT_FEATURE_NAMES, formant_features(np.zeros(TICK_N), FS), strict=True))
    assert [features[f"f{i}"] for i in range(1, 5)] == [MISSING_FORMANT_HZ] * 4
    assert [features[f"b{i}"] for i in range(1, 5)] == [MISSING_BANDWIDTH_HZ] * 4
    assert features["energy_db"] == SILENCE_DB and features["centroid_hz"] == 0.0


@pytest.mark.parametrize("material", MATERIALS)
def test_stationary_lowest_formant_of_pour_in_rises_with_fill(material):
    """The stationary model's property: its air column dominates the spectrum, so the paper's Eq. 4
    formants (LPC) find it. Under realistic splash (the events model, real pours) they are not expected
    to (issue 29: the Eq. 4 features do not hear the fill); the listener does
    (`test_pour_in_pitch_rises_as_the_cup_fills`)."""
    medians = []
    for fill in (0.1, 0.5, 0.9):
        tick = label_tick(material, POUR_IN, fill)
        windows = render_steady(tick, n_ticks=21, config=STATIONARY).reshape(-1, TICK_N)
        medians.append(float(np.median(formant_features_batch(windows, FS)[:, 0])))
        assert abs(medians[-1] / first_resonance_hz(fill) - 1) < 0.15, (fill, medians)
    assert medians[0] < medians[1] < medians[2], medians


@pytest.mark.parametrize("material", MATERIALS)
def test_formant_energy_separates_noise_from_pouring(material):
    energy = {}
    for label in (NOISE, POUR_IN, POUR_OUT):
        windows = render_steady(label_tick(material, label, joint_speed=1.0), n_ticks=11).reshape(-1, TICK_N)
        energy[label] = formant_features_batch(windows, FS)[:, FORMANT_FEATURE_NAMES.index("energy_db")]
    assert energy[NOISE].max() < min(energy[POUR_IN].min(), energy[POUR_OUT].min()) - 10


def test_batch_matches_single_windows():
    windows = np.stack([_noise_through_resonators(seed) for seed in range(5)] + [np.zeros(TICK_N)])
    batch = formant_features_batch(windows, FS)
    single = np.stack([formant_features(window, FS) for window in windows])
    np.testing.assert_allclose(batch, single, rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: formant_features(np.zeros((2, TICK_N)), FS), "1-D"),
        (lambda: formant_features_batch(np.zeros(TICK_N), FS), "2-D"),
        (lambda: formant_features(np.zeros(0), FS), "empty"),
        (lambda: formant_features_batch(np.zeros((0, TICK_N)), FS), "empty"),
        (lambda: formant_features(np.array([0.0, np.nan, 0.0]), FS), "NaN"),
        (lambda: formant_features(np.array([0.0, np.inf, 0.0]), FS), "infinite"),
        (lambda: formant_features(np.zeros(TICK_N), 0), "sample_rate"),
        (lambda: formant_features(np.zeros(TICK_N), -FS), "sample_rate"),
    ],
)
def test_formants_reject_bad_input(call, message):
    with pytest.raises(ValueError, match=message):
        call()
