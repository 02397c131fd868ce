"""The audio labeler on recordings it was not designed around: gain, buried resonances, one kind of
pour, flicker, AAC. The recordings come from `ucmr_policy.testing.pour_audio` (first principles, not
our synthesizer), so passing here is not the synthesizer agreeing with itself."""

import numpy as np
import pytest

from ucmr_policy.audio.labeler import (
    AudioLabeler,
    LabelerConfig,
    LabelerError,
    accuracy_table,
    segment_viterbi,
    track_windows,
)
from ucmr_policy.audio.realism import AudioRealism, aac_round_trip, realism_preset
from ucmr_policy.audio.resonance import track_resonance
from ucmr_policy.constants import NOISE, POUR_IN, POUR_OUT
from ucmr_policy.testing.pour_audio import PourRecipe, Segment, mixed_layouts, pour_dataset, pour_in_layouts

SR = 48_000


def fitted(audio, episodes, frames, config=None):
    return AudioLabeler.fit_audio(audio, episodes, frames, SR, config)


@pytest.fixture(scope="module")
def mixed():
    return pour_dataset(mixed_layouts(9), PourRecipe(), seed=1)


def segments(labels: np.ndarray) -> list[int]:
    edges = np.flatnonzero(np.diff(labels)) + 1
    return np.diff(np.concatenate(([0], edges, [len(labels)]))).tolist()


def test_a_mixed_set_gets_all_three_classes_right(mixed):
    audio, truth, episodes, frames = mixed
    labeler = fitted(audio, episodes, frames)
    assert labeler.report["kinds_found"] in (["pour_in", "pour_out"], ["pour_out", "pour_in"])
    assert accuracy_table(labeler.label_audio(audio, episodes, frames, SR), truth)["accuracy"] >= 0.95


@pytest.mark.parametrize("gain_db", [-30.0, 30.0])
def test_labels_do_not_change_with_the_recording_gain(mixed, gain_db):
    audio, _, episodes, frames = mixed
    labeler = fitted(audio, episodes, frames)
    before = labeler.label_audio(audio, episodes, frames, SR)
    louder = audio * 10 ** (gain_db / 20)
    assert (labeler.label_audio(louder, episodes, frames, SR) == before).mean() >= 0.98
    refit = fitted(louder, episodes, frames)  # and a labeler fitted at the other gain agrees too
    assert (refit.label_audio(louder, episodes, frames, SR) == before).mean() >= 0.98


def test_a_resonance_buried_10_db_under_splash_is_still_pour_in():
    """During pour-in the broadband splash carries 10 dB more power than the resonated sound."""
    audio, truth, episodes, frames = pour_dataset(mixed_layouts(9), PourRecipe(splash_db=10.0), seed=2)
    labels = fitted(audio, episodes, frames).label_audio(audio, episodes, frames, SR)
    assert (labels[truth == POUR_IN] == POUR_IN).mean() >= 0.90


def test_a_set_of_pour_in_recordings_gets_no_pour_out():
    layouts = pour_in_layouts(8, rng_seed=3)
    audio, truth, episodes, frames = pour_dataset(layouts, PourRecipe(), seed=3)
    labeler = fitted(audio, episodes, frames)
    labels = labeler.label_audio(audio, episodes, frames, SR)
    assert labeler.report["kinds_found"] == ["pour_in"]
    assert (labels == POUR_OUT).mean() <= 0.02
    assert (labels[truth == POUR_IN] == POUR_IN).mean() >= 0.95


def test_a_recording_that_is_nearly_all_pour_is_still_pour_in(mixed):
    """A clip trimmed to the pour, 4 % of it quiet: its noise floor must come from those few quiet
    windows, not from a percentile of all windows that lands inside the pour."""
    audio, _, episodes, frames = mixed
    labeler = fitted(audio, episodes, frames)
    layout = [Segment(NOISE, 4), Segment(POUR_IN, 200, 600.0, 1500.0), Segment(NOISE, 4)]
    clip, truth, clip_episodes, clip_frames = pour_dataset([layout], PourRecipe(), seed=5)
    labels = labeler.label_audio(clip, clip_episodes, clip_frames, SR)
    assert (labels[truth == POUR_IN] == POUR_IN).mean() >= 0.90


def test_one_silent_window_does_not_set_the_noise_floor():
    """A recording's first window is often near-silent (a codec's priming, a simulator's first step)."""
    audio, _, _, _ = pour_dataset(mixed_layouts(1), PourRecipe(), seed=6)
    silent_start = audio.copy()
    silent_start[0] *= 1e-2  # 40 dB below the rest of the quiet lead-in, still above the audible floor
    before, after = track_resonance(audio, SR).level_db, track_resonance(silent_start, SR).level_db
    assert np.abs(after[1:] - before[1:]).max() <= 0.5


def test_two_vessels_pouring_in_are_one_kind_of_sound():
    """A damped and a ringing vessel differ in how concentrated their sound is, so the loud windows form
    two clusters; both climb, so they are one kind (pour-in), not pour-in and an invented second kind."""
    layouts = pour_in_layouts(8, rng_seed=3)
    damped = pour_dataset(layouts[:4], PourRecipe(resonance_q=4.0, splash_db=0.0), seed=3)
    ringing = pour_dataset(layouts[4:], PourRecipe(resonance_q=30.0, splash_db=-20.0), seed=4)
    audio = np.concatenate([damped[0], ringing[0]])
    episodes, frames = np.concatenate([damped[2], ringing[2] + 100]), np.concatenate([damped[3], ringing[3]])
    labeler = fitted(audio, episodes, frames)
    assert labeler.report["kinds_found"] == ["pour_in"]
    assert (labeler.label_audio(audio, episodes, frames, SR) == POUR_OUT).mean() <= 0.02


def test_labels_do_not_flicker(mixed):
    """With a minimum longer than some true segments, none of the labeler's segments is shorter."""
    audio, truth, episodes, frames = mixed
    minimum = 15
    assert min(min(segments(truth[episodes == e])) for e in np.unique(episodes)) < minimum
    labeler = fitted(audio, episodes, frames, LabelerConfig(min_segment_frames=minimum))
    labels = labeler.label_audio(audio, episodes, frames, SR)
    for e in np.unique(episodes):
        assert min(segments(labels[episodes == e])) >= minimum


def test_the_segment_smoother_keeps_every_segment_at_least_the_minimum():
    """On emissions that alternate every window, the unsmoothed argmax is all 1-window segments."""
    rng = np.random.default_rng(0)
    emissions = rng.normal(size=(200, 3)) * 3
    assert min(segments(np.argmax(emissions, axis=1))) == 1
    for m in (1, 3, 7):
        labels = segment_viterbi(emissions, m, switch_penalty=0.5)
        assert min(segments(labels)) >= m
    clear = np.full((30, 3), -10.0)
    clear[:12, 0] = clear[12:, 2] = 0.0  # two long, unambiguous segments stay exactly as they are
    np.testing.assert_array_equal(segment_viterbi(clear, 5, 2.0), [0] * 12 + [2] * 18)
    assert segment_viterbi(clear[:3], 5, 2.0).tolist() == [0, 0, 0]  # shorter than the minimum: one segment


def test_an_aac_round_trip_keeps_the_labels(mixed):
    audio, _, episodes, frames = mixed
    labeler = fitted(audio, episodes, frames)
    before = labeler.label_audio(audio, episodes, frames, SR)
    coded = np.concatenate(
        [
            aac_round_trip(audio[episodes == e].reshape(-1), SR, 96_000).reshape(-1, audio.shape[1])
            for e in np.unique(episodes)
        ]
    )
    assert not np.allclose(coded, audio, atol=1e-3)  # the codec did change the samples
    assert (labeler.label_audio(coded, episodes, frames, SR) == before).mean() >= 0.95


def test_aac_round_trip_stays_aligned_with_the_frames():
    t = np.arange(SR) / SR
    x = 0.3 * np.sin(2 * np.pi * 440 * t) * (t > 0.5)  # silent, then a tone from exactly 0.5 s
    y = aac_round_trip(x, SR, 128_000)
    assert len(y) == len(x)
    onset = np.flatnonzero(np.abs(y) > 0.05)[0] / SR
    assert abs(onset - 0.5) < 0.025  # within half a window (the codec's pre-echo spreads < 1 frame)
    assert abs(float(np.corrcoef(x[SR // 2 + 2000 :], y[SR // 2 + 2000 :])[0, 1])) > 0.99  # same phase: aligned


def test_realism_stages_do_what_they_say():
    rng = np.random.default_rng(0)
    x = pour_dataset([[Segment(NOISE, 10), Segment(POUR_IN, 40), Segment(NOISE, 10)]])[0].reshape(-1)
    assert np.array_equal(AudioRealism().apply(x, SR, rng), x.astype(np.float32))  # identity by default
    quieter = AudioRealism(gain_db=-20).apply(x, SR, rng)
    assert np.sqrt(np.mean(quieter**2) / np.mean(x**2)) == pytest.approx(0.1, rel=1e-3)
    clipped = AudioRealism(clip_drive_db=6).apply(x, SR, rng)
    assert np.mean(np.isclose(np.abs(clipped), np.abs(clipped).max())) > 0.001  # flat tops
    wet = AudioRealism(mic_distance_m=2.0, reverb_rt60_s=0.5).apply(x, SR, rng)
    tail = slice(int(50.2 * 0.05 * SR), int(51 * 0.05 * SR))  # just after the pour stops
    assert np.std(wet[tail]) > 3 * np.std(x[tail])  # the room rings on
    noisy = AudioRealism(noise_snr_db=20).apply(x, SR, rng)
    quiet = slice(0, int(10 * 0.05 * SR))
    assert np.std(noisy[quiet]) > 3 * np.std(x[quiet])
    with pytest.raises(ValueError, match="preset must be one of"):
        realism_preset("studio")
    with pytest.raises(ValueError, match="a room needs a distance"):
        AudioRealism(reverb_rt60_s=0.5)


def test_a_labeler_saves_as_json_and_refuses_bad_input(mixed, tmp_path):
    audio, _, episodes, frames = mixed
    labeler = fitted(audio, episodes, frames)
    labeler.save(tmp_path / "labeler.json")
    again = AudioLabeler.load(tmp_path / "labeler.json")
    np.testing.assert_array_equal(
        again.label_audio(audio, episodes, frames, SR), labeler.label_audio(audio, episodes, frames, SR)
    )
    with pytest.raises(LabelerError, match="wrong sample rate"):
        labeler.label_audio(audio, episodes, frames, 16_000)
    with pytest.raises(LabelerError, match="one entry per window"):
        track_windows(audio, episodes[:-1], frames, SR)
    old = labeler.to_dict() | {"version": 1}
    with pytest.raises(LabelerError, match="refit"):
        AudioLabeler.from_dict(old)
    with pytest.raises(LabelerError, match="max_loud_kinds.*min_segment_frames"):
        LabelerConfig(max_loud_kinds=3, min_segment_frames=0)
    quiet = pour_dataset([[Segment(NOISE, 60)] for _ in range(4)])
    with pytest.raises(LabelerError, match="single-class"):
        fitted(quiet[0], quiet[2], quiet[3])


def test_simulated_sand_on_the_table_is_pour_out():
    """Sand's table hiss has a sharp spectral edge that reads as a salient "ridge": split by ridge salience
    and share, its windows became a kind that stands out more than the pour-in kind, which is not physical
    (a stream on a table has no column), so the fit splits by share alone and the hiss is pour-out."""
    from data_tools import labeler_robustness as rob

    fit = rob.simulated("sand", demos=8, explore=4, seed=100, sample_rate=SR)
    held = rob.simulated("sand", demos=8, explore=4, seed=200, sample_rate=SR)
    labeler = fitted(fit.audio, fit.episode, fit.frame)
    recall = accuracy_table(labeler.label_audio(held.audio, held.episode, held.frame, SR), held.truth)["recall"]
    assert recall["pour_out"] >= 0.9 and recall["pour_in"] >= 0.9, recall
