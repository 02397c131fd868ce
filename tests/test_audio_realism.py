"""Audio statistics on constructed signals, and the "events" pour model against the real pour clips."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from data_tools.real_pours import load_real_pours, real_pours_dir
from ucmr_policy.audio import statistics
from ucmr_policy.audio.realism import realism_preset
from ucmr_policy.audio.statistics import ANALYSIS_RATE, STATISTIC_NAMES, recording_statistics
from ucmr_policy.audio.synthesis import AudioConfig, PouringSynth, TickAcoustics
from ucmr_policy.constants import TICK_S
from ucmr_policy.physics import air_column_resonances

FS = 48_000
CUP_RADIUS_M, CUP_HEIGHT_M = 0.035, 0.09


def _stats(x: np.ndarray, rate: int = ANALYSIS_RATE) -> dict:
    return recording_statistics(x, rate)


@pytest.fixture(scope="module")
def constructed():
    rng = np.random.default_rng(0)
    n = 3 * ANALYSIS_RATE
    t = np.arange(n) / ANALYSIS_RATE
    impulses = 1e-4 * rng.standard_normal(n)
    impulses[:: ANALYSIS_RATE // 20] = 1.0
    return {
        "white": _stats(0.1 * rng.standard_normal(n)),
        "tone": _stats(0.1 * np.sin(2 * np.pi * 700 * t) + 1e-3 * rng.standard_normal(n)),
        "impulses": _stats(impulses),
        "pink": _stats(scipy.signal.lfilter([1.0], [1.0, -0.99], rng.standard_normal(n))),  # ~ -6 dB/octave
    }


def test_impulse_train_is_impulsive_and_counted(constructed):
    impulses, white = constructed["impulses"], constructed["white"]
    assert impulses["crest_factor_db"] > 12 > white["crest_factor_db"]
    assert impulses["kurtosis"] > 100 and abs(white["kurtosis"]) < 0.5
    assert 18 <= impulses["onset_rate_hz"] <= 21  # 20 impulses per second
    assert white["onset_rate_hz"] < 1  # steady noise has no onsets


def test_flatness_and_ridge_salience(constructed):
    white, tone = constructed["white"], constructed["tone"]
    assert white["spectral_flatness"] > 0.75 and tone["spectral_flatness"] < 0.01
    assert tone["ridge_salience_db"] > 40 and white["ridge_salience_db"] < 8


def test_spectral_slope(constructed):
    assert abs(constructed["white"]["spectral_slope_db_per_octave"]) < 1
    assert -7.5 < constructed["pink"]["spectral_slope_db_per_octave"] < -4.5


def test_loud_windows_pick_the_loud_stretch():
    rng = np.random.default_rng(1)
    n = 20 * statistics.window_length()
    quiet, loud = 1e-3 * rng.standard_normal(n), 0.1 * rng.standard_normal(n)
    mask = statistics.loud_windows(np.concatenate((quiet, loud, quiet)))
    assert mask.size == 60 and not mask[:20].any() and mask[20:40].all() and not mask[40:].any()


# -- the "events" model --------------------------------------------------------------------------


def _tick(flow_in: float, fill: float, fill_end: float | None = None, flow_out: float = 0.0) -> TickAcoustics:
    def column(f: float) -> float:
        return CUP_HEIGHT_M * (1 - f)

    return TickAcoustics(TICK_S, "water", flow_in, flow_out, 1.5, column(fill),
                         column(fill if fill_end is None else fill_end), CUP_RADIUS_M, 0.3)  # fmt: skip


def _render(ticks, seed: int = 0, model: str = "events") -> np.ndarray:
    synth = PouringSynth(AudioConfig(pour_model=model), np.random.default_rng(seed))
    return np.concatenate([synth.render(t) for t in ticks]).astype(np.float64)


def _fill_ticks(start: float = 0.1, end: float = 0.8, n: int = 160, flow: float = 25.0) -> list[TickAcoustics]:
    fills = np.linspace(start, end, n + 1)
    return [_tick(flow, a, b) for a, b in zip(fills[:-1], fills[1:], strict=True)]


@pytest.fixture(scope="module")
def real_range():
    if real_pours_dir() is None:
        pytest.skip("no real pour recordings (tests/data/real_pours/ or UCMR_REAL_POURS)")
    values = []
    for clip in load_real_pours(ANALYSIS_RATE):
        selected = None if clip.trimmed else statistics.loud_windows(clip.samples)
        values.append(recording_statistics(clip.samples, clip.sample_rate, selected))
    return {n: (min(v[n] for v in values), max(v[n] for v in values)) for n in STATISTIC_NAMES}


def test_events_pour_in_is_inside_the_real_range(real_range):
    stats = recording_statistics(_render(_fill_ticks())[FS:], FS)  # past the first second's ramp-up
    outside = _outside(stats, real_range)
    assert not outside, outside


def _outside(stats: dict, real_range: dict) -> dict:
    """The statistics outside the real clips' range, with their values and the range."""
    return {
        n: (stats[n], real_range[n]) for n in STATISTIC_NAMES if not real_range[n][0] <= stats[n] <= real_range[n][1]
    }


def test_events_pour_in_through_the_kitchen_chain_is_inside_the_real_range(real_range):
    """The "kitchen" chain (the real phone clip's conditions: phone 0.3 m away, short decay, AAC) keeps the
    events model inside the real clips' range on every statistic; the "phone" chain's 1 m room does not
    (it smears the transients: crest factor, kurtosis and onset rate fall below every real clip's)."""
    pour = _render(_fill_ticks())
    heard = {name: realism_preset(name).apply(pour, FS, np.random.default_rng(0))[FS:] for name in ("kitchen", "phone")}
    kitchen = _outside(recording_statistics(heard["kitchen"], FS), real_range)
    assert not kitchen, kitchen
    phone = _outside(recording_statistics(heard["phone"], FS), real_range)
    assert {"crest_factor_db", "onset_rate_hz"} <= set(phone), phone


def test_stationary_pour_in_has_too_few_onsets(real_range):
    # What the statistics were chosen for: today's default model is told apart from real pours.
    stats = recording_statistics(_render(_fill_ticks(), model="stationary")[FS:], FS)
    assert stats["onset_rate_hz"] < real_range["onset_rate_hz"][0]


def _mean_spectrum_peak_hz(x: np.ndarray, low: float, high: float) -> float:
    freqs, psd = scipy.signal.welch(x, FS, nperseg=8192)
    band = (freqs >= low) & (freqs <= high)
    return float(freqs[band][np.argmax(psd[band])])


@pytest.mark.parametrize(("fill_a", "fill_b"), [(0.2, 0.6), (0.4, 0.8)])
def test_events_air_column_still_rises_with_fill(fill_a, fill_b):
    peaks = []
    for fill in (fill_a, fill_b):
        f1 = air_column_resonances(CUP_HEIGHT_M * (1 - fill), CUP_RADIUS_M, 1)[0]
        x = _render([_tick(25.0, fill)] * 80)[FS // 2 :]
        peak = _mean_spectrum_peak_hz(x, 0.6 * f1, 1.6 * f1)  # the column's peak, above the events' hump
        assert abs(peak / f1 - 1) < 0.1, (fill, peak, f1)
        peaks.append(peak)
    assert peaks[1] > 1.2 * peaks[0]


def test_events_pour_out_has_no_air_column():
    # The same splash events on the table: no peak at the cup's first mode, unlike pour-in.
    fill = 0.5
    f1 = air_column_resonances(CUP_HEIGHT_M * (1 - fill), CUP_RADIUS_M, 1)[0]

    def prominence_db(x: np.ndarray) -> float:
        freqs, psd = scipy.signal.welch(x, FS, nperseg=8192)
        at = np.argmin(np.abs(freqs - f1))
        around = (freqs > f1 / 1.41) & (freqs < f1 * 1.41)
        return float(10 * np.log10(psd[at - 3 : at + 4].max() / np.median(psd[around])))

    into = _render([_tick(25.0, fill)] * 60)[FS // 2 :]
    out = _render([_tick(0.0, fill, flow_out=25.0)] * 60)[FS // 2 :]
    assert prominence_db(into) > 6 > prominence_db(out)


def test_events_are_deterministic_and_seeded():
    ticks = _fill_ticks(n=40) + [_tick(0.0, 0.8, flow_out=15.0)] * 10 + [_tick(0.0, 0.8)] * 10
    first = _render(ticks, seed=3)
    np.testing.assert_array_equal(first, _render(ticks, seed=3))
    assert not np.array_equal(first, _render(ticks, seed=4))
    synth = PouringSynth(AudioConfig(pour_model="events"), np.random.default_rng(99))
    for t in ticks[:15]:
        synth.render(t)
    synth.reset(np.random.default_rng(3))
    np.testing.assert_array_equal(first, np.concatenate([synth.render(t) for t in ticks]).astype(np.float64))


def _boundary_jump_ratio(x: np.ndarray) -> float:
    n = round(TICK_S * FS)
    steps = np.abs(np.diff(x))
    at_boundary = np.zeros(steps.size, dtype=bool)
    at_boundary[n - 1 :: n] = True
    return float(steps[at_boundary].mean() / steps[~at_boundary].mean())


def test_events_join_across_ticks_without_clicks():
    ticks = _fill_ticks(0.05, 0.95, 120, 20.0)
    assert _boundary_jump_ratio(_render(ticks)) < 2.0
    synth, forgetful = PouringSynth(AudioConfig(pour_model="events"), np.random.default_rng(0)), []
    for i, t in enumerate(ticks):  # the check has teeth: losing every state each tick clicks
        synth.reset(np.random.default_rng(i))
        forgetful.append(synth.render(t))
    assert _boundary_jump_ratio(np.concatenate(forgetful).astype(np.float64)) > 2.0


def test_pour_model_is_checked():
    with pytest.raises(ValueError, match="pour_model"):
        AudioConfig(pour_model="bubbly")
