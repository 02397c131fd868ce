"""The labeler on real pours (tests/data/real_pours/): the trimmed phone clip is all pouring into an
empty container, so nearly every window must be pour-in, and no real clip is a stream on a table.

Before the listener, the labeler called 0-55 % of the phone clip pour-in: its loud/quiet split (Otsu)
cut the trimmed pour in two and named the quieter half noise, and a second "kind" of loud window
found inside the one pour was named pour-out."""

import numpy as np
import pytest

from data_tools import labeler_robustness as rob
from data_tools.real_pours import as_windows, load_real_pours, real_pours_dir
from ucmr_policy.audio.labeler import AudioLabeler, LabelerConfig, track_windows
from ucmr_policy.constants import DEFAULT_SAMPLE_RATE, NOISE, POUR_IN, POUR_OUT, window_samples

SR = DEFAULT_SAMPLE_RATE
pytestmark = pytest.mark.skipif(real_pours_dir() is None, reason="no real pour recordings (tests/data/real_pours/)")


@pytest.fixture(scope="module")
def real():
    pours = load_real_pours(SR)
    windows = [as_windows(p.samples, window_samples(SR)) for p in pours]
    episode = np.concatenate([np.full(len(w), i) for i, w in enumerate(windows)])
    frame = np.concatenate([np.arange(len(w)) for w in windows])
    return pours, track_windows(np.concatenate(windows), episode, frame, SR)


def shares(labels: np.ndarray) -> dict:
    return {name: float((labels == code).mean()) for name, code in (("in", POUR_IN), ("out", POUR_OUT))}


def test_fitted_on_the_trimmed_phone_clip_alone_it_is_pour_in(real):
    pours, tracks = real
    phone = tracks.select(tracks.episode_index == 0)
    got = shares(AudioLabeler.fit(phone, SR).predict(phone))
    assert got["in"] >= 0.90 and got["out"] <= 0.05, got


def test_fitted_on_the_real_clips_together(real):
    pours, tracks = real
    labels = AudioLabeler.fit(tracks, SR).predict(tracks)
    assert shares(labels[tracks.episode_index == 0])["in"] >= 0.90
    for e, pour in enumerate(pours):  # no real clip is water on a table
        assert shares(labels[tracks.episode_index == e])["out"] <= 0.05, pour.name


def test_fitted_on_simulated_water_and_applied_to_real_pours(real):
    """Fitted on scripted simulated water episodes (successes, spills and exploration: all three
    classes), then applied unchanged to the real clips."""
    pours, tracks = real
    sim = rob.simulated("water", demos=6, explore=2, seed=300, sample_rate=SR)
    labeler = AudioLabeler.fit_audio(sim.audio, sim.episode, sim.frame, SR)
    assert sorted(labeler.report["kinds_found"]) == ["pour_in", "pour_out"]
    labels = labeler.predict(tracks)
    assert shares(labels[tracks.episode_index == 0])["in"] >= 0.90
    for e, pour in enumerate(pours):
        assert shares(labels[tracks.episode_index == e])["out"] <= 0.05, pour.name


def test_the_quiet_cap_is_what_keeps_the_trimmed_pour_out_of_noise(real):
    """Shown, so the cap is not decoration: without it the trimmed pour's quieter half is noise."""
    _, tracks = real
    phone = tracks.select(tracks.episode_index == 0)
    uncapped = AudioLabeler.fit(phone, SR, LabelerConfig(max_quiet_db=1e9)).predict(phone)
    assert (uncapped == NOISE).mean() > 0.2
