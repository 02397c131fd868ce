"""The listener (ucmr_policy/audio/listener.py): the air-column resonance on real pours, fill, pour-out."""

import numpy as np
import pytest
import scipy.signal

from data_tools.real_pours import as_windows, load_real_pours, real_pours_dir
from ucmr_policy.audio.listener import (
    ListenerConfig,
    ResonanceListener,
    fill_estimate,
    listen,
    pour_out_heard,
    resonance_hz_feature,
)
from ucmr_policy.constants import DEFAULT_SAMPLE_RATE, window_samples
from ucmr_policy.physics import air_column_m, air_column_resonances, cylinder_capacity_ml, fill_ml_from_resonance

SR = DEFAULT_SAMPLE_RATE
N = window_samples(SR)
START_WINDOWS = 20  # "the start of the pour": the first second in which a resonance is heard

needs_real = pytest.mark.skipif(real_pours_dir() is None, reason="no real pour recordings (tests/data/real_pours/)")


@pytest.fixture(scope="module")
def phone():
    return load_real_pours(SR)[0]


def _spearman(a, b) -> float:
    from scipy.stats import spearmanr

    return float(spearmanr(a, b).correlation)


@needs_real
def test_real_phone_clip_resonance_starts_at_the_quarter_wave_mode_and_rises(phone):
    """The annotated clip (19.7 cm column, 3.0 cm radius, empty at the start): the tracked resonance of
    its first heard second is within 15 % of c / 4(L + 0.6a), and it rises through the pour."""
    track = listen(as_windows(phone.samples, N), SR)
    heard = np.flatnonzero(track.heard)
    assert len(heard) >= 0.6 * len(track.resonance_hz)  # heard through most of the pour
    predicted = air_column_resonances(phone.container.height_m, phone.container.radius_m)[0]
    start = float(np.median(track.resonance_hz[heard[:START_WINDOWS]]))
    assert abs(start / predicted - 1) <= 0.15, (start, predicted)
    assert _spearman(heard, track.resonance_hz[heard]) >= 0.6


@needs_real
def test_a_per_window_peak_picker_misses_what_the_listener_hears(phone):
    """The reason for the context median and the ridge path: on the real clip the loudest whitened band
    of single 50 ms windows is not the resonance (shown, so the listener's machinery is not decoration)."""
    windows = as_windows(phone.samples, N)
    one = ListenerConfig(context_windows=1, jump_penalty_db=0.0, third_mode_weight=0.0)
    naive = listen(windows, SR, one).ridge_hz
    predicted = air_column_resonances(phone.container.height_m, phone.container.radius_m)[0]
    assert abs(float(np.median(naive[20:40])) / predicted - 1) > 0.15 or _spearman(np.arange(len(naive)), naive) < 0.6


@needs_real
def test_streaming_gives_the_recordings_numbers_and_gain_cancels(phone):
    windows = as_windows(phone.samples, N)[:120]
    whole = listen(windows, SR)
    listener = ResonanceListener(SR, N)
    one_by_one = np.array([listener.listen(w) for w in windows])
    np.testing.assert_allclose(one_by_one[:, 0], whole.resonance_hz, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(one_by_one[:, 2], whole.level_db, atol=1e-3)
    quiet = listen(windows * 10 ** (-30 / 20), SR)  # a phone 30 dB less sensitive
    np.testing.assert_allclose(quiet.resonance_hz, whole.resonance_hz, rtol=1e-4, atol=1e-3)
    listener.reset()
    assert listener.listen(windows[0])[0] == pytest.approx(float(whole.resonance_hz[0]), abs=1e-3)


@needs_real
@pytest.mark.parametrize("floor_windows", [1, 3, 6])
def test_streams_heard_side_by_side_give_each_stream_s_own_numbers(phone, floor_windows):
    """One listener over several streams (a rollout's envs) = one listener per stream, chunk after chunk
    (the first chunks are shorter than the context: the recording's start)."""
    config = ListenerConfig(floor_windows=floor_windows)
    windows = as_windows(phone.samples, N)[:96]
    streams = np.stack([windows[:48], windows[48:], windows[:48] * 0.01 + windows[48:] * 0.5])
    together = ResonanceListener(SR, N, config, streams=len(streams))
    alone = [ResonanceListener(SR, N, config) for _ in streams]
    edges = [0, 1, 3, 8, 28, 48]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        heard = together.listen_streams(streams[:, lo:hi])
        for i, listener in enumerate(alone):
            own = listener.listen_chunk(streams[i, lo:hi])
            for name in ("resonance_hz", "salience_db", "level_db", "ridge_hz"):
                np.testing.assert_array_equal(getattr(heard, name)[i], getattr(own, name), err_msg=f"{name}, {lo}:{hi}")
    assert np.any(heard.heard) and not np.array_equal(heard.resonance_hz[0], heard.resonance_hz[1])
    with pytest.raises(ValueError, match="use listen_streams"):
        together.listen_chunk(windows[:4])


LEAD_IN = 10  # quiet room windows before the pour: the listener's floor


def _splashy_resonance(f_hz: np.ndarray, seed: int = 0, resonance_db: float = -6.0) -> np.ndarray:
    """`LEAD_IN` quiet windows, then windows of a noise-driven resonance at f_hz[t] (Q 12) under louder
    broadband clicks and noise."""
    rng = np.random.default_rng(seed)
    out = list(rng.standard_normal((LEAD_IN, N)) * 1e-3)
    for f in f_hz:
        b, a = scipy.signal.iirpeak(f, 12.0, SR)
        res = scipy.signal.lfilter(b, a, rng.standard_normal(N))
        res *= 10 ** (resonance_db / 20) / res.std()
        clicks = np.zeros(N)
        clicks[rng.integers(0, N, 6)] = rng.choice([-1, 1], 6) * 8.0
        out.append(res + rng.standard_normal(N) * 0.3 + clicks)
    return np.stack(out)


def test_tracks_a_weak_resonance_under_clicks_within_two_percent():
    """A mode rising 900 -> 2400 Hz in 4 s (faster than the real clip's), 6 dB under the noise floor of
    its window and under clicks 20 dB above it; compared with the mode the context median centres on
    (2 windows ago: the lag `fill_estimate` corrects)."""
    truth = np.geomspace(900.0, 2400.0, 80)
    lag = (ListenerConfig().context_windows - 1) // 2
    hz = listen(_splashy_resonance(truth), SR).resonance_hz[LEAD_IN:]
    assert (hz[5:] > 0).all()
    np.testing.assert_allclose(hz[5:], truth[5 - lag : len(truth) - lag], rtol=0.06)
    assert np.median(np.abs(hz[5:] / truth[5 - lag : len(truth) - lag] - 1)) < 0.02


def test_no_resonance_is_heard_in_plain_noise_and_loud_noise_is_pour_out():
    rng = np.random.default_rng(1)
    quiet = rng.standard_normal((20, N)) * 1e-3
    loud = rng.standard_normal((40, N)) * 0.3  # a stream on the table: loud, broadband, no cavity
    track = listen(np.concatenate([quiet, loud]), SR)
    assert not track.heard[20:].any()
    out = pour_out_heard(track)
    assert not out[:20].any() and out[23:].all()
    resonant = listen(_splashy_resonance(np.full(40, 1500.0), resonance_db=6.0), SR)
    assert not pour_out_heard(resonant)[LEAD_IN + 5 :].any()


def test_fill_from_resonance_inverts_the_air_column_law():
    radius, height = 0.035, 0.052
    volumes = np.linspace(5.0, 195.0, 20)
    modes = [air_column_resonances(air_column_m(v, radius, height), radius)[0] for v in volumes]
    np.testing.assert_allclose(fill_ml_from_resonance(np.array(modes), radius, height), volumes, atol=1e-6)
    assert np.isnan(fill_ml_from_resonance(0.0, radius, height))
    assert fill_ml_from_resonance(10.0, radius, height) == 0.0  # below the empty cup's mode: empty


def test_fill_estimate_follows_the_heard_fill_holds_it_and_ignores_one_clatter():
    radius, height = 0.035, 0.052
    cap = cylinder_capacity_ml(radius, height)
    truth = np.concatenate([np.zeros(10), np.linspace(0.0, 0.6 * cap, 60), np.full(30, 0.6 * cap)])
    modes = np.array([air_column_resonances(air_column_m(v, radius, height), radius)[0] for v in truth])
    hz = np.where((np.arange(100) >= 10) & (np.arange(100) < 70), modes, 0.0)
    cfg = ListenerConfig(context_windows=1)  # no context lag in constructed numbers
    est = fill_estimate(hz, radius, height, cfg)
    assert np.all(est.ml[:10] == 0)
    np.testing.assert_allclose(est.ml[20:70], truth[20:70], atol=1.0)
    np.testing.assert_allclose(est.ml[70:], truth[69], atol=1.0)  # the pour stopped: the cup keeps it
    assert np.all(est.std_ml[20:] < 5.0)  # inside the quantitative task's tolerance
    clatter = hz.copy()
    clatter[85] = 950.0  # one loud window after the pour: a clatter, not a pour into an empty cup
    np.testing.assert_allclose(fill_estimate(clatter, radius, height, cfg).ml[85:], est.ml[85:], atol=1e-4)
    whine = hz.copy()  # after the pour, the arm's gear whine for half a second ...
    whine[80:90] = 1050.0  # ... below the empty cup's mode: not this cup's column
    np.testing.assert_allclose(fill_estimate(whine, radius, height, cfg).ml[80:], est.ml[80:], atol=1e-4)
    whine[80:90] = modes[20]  # ... at a pitch of a much emptier cup: a cup does not empty itself
    np.testing.assert_allclose(fill_estimate(whine, radius, height, cfg).ml[80:], est.ml[80:], atol=1e-4)


def test_dataset_feature_shape_and_bad_input():
    feature = resonance_hz_feature(_splashy_resonance(np.full(12, 1200.0)), SR)
    assert feature.shape == (LEAD_IN + 12, 1) and feature.dtype == np.float32
    with pytest.raises(ValueError, match="NaN"):
        listen(np.full((3, N), np.nan), SR)
    with pytest.raises(ValueError, match="shape"):
        listen(np.zeros(N), SR)
    with pytest.raises(ValueError) as err:
        ListenerConfig(min_hz=-1, context_windows=0, move_penalty_db=-1)
    assert "min_hz" in str(err.value) and "context_windows" in str(err.value) and "move_penalty_db" in str(err.value)
