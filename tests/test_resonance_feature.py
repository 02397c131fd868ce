"""The dataset feature `observation.resonance_hz`: taken from the sound a microphone gives (after the
realism chain), kept whole through the journal, and drawn over the spectrogram by `ucmr-inspect --html`.

The collected and converted datasets' feature is checked against the listener in tests/test_data_tools.py
(it needs that file's collected dataset).
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from data_tools.schema import EpisodeArrays, EpisodeRecord, SchemaError, make_features
from ucmr_policy.audio.listener import resonance_hz_feature
from ucmr_policy.constants import DEFAULT_SAMPLE_RATE, window_samples

SR = DEFAULT_SAMPLE_RATE
N = window_samples(SR)


def _arrays(t: int = 6, size: int = 32) -> EpisodeArrays:
    rng = np.random.default_rng(0)
    return EpisodeArrays(
        image=rng.integers(0, 255, (t, size, size, 3), dtype=np.uint8),
        audio=rng.normal(0, 0.01, (t, N)).astype(np.float32),
        formants=np.zeros((t, 10), np.float32),
        resonance_hz=np.linspace(0, 900, t, dtype=np.float32)[:, None],
        state=np.zeros((t, 7), np.float32),
        action=np.zeros((t, 4), np.float32),
        action_mask=np.zeros(t, np.float32),
        performer=np.zeros(t, np.int64),
        gt_label=np.zeros(t, np.int64),
        task="pour water into the cup",
    )


def test_episode_arrays_check_and_journal_the_resonance(tmp_path):
    features = make_features(32, SR)
    arrays = _arrays()
    arrays.check(features)
    arrays.save_npz(tmp_path / "ep.npz", EpisodeRecord(episode_index=0, kind="demo", performer="human", length=6))
    again, _ = EpisodeArrays.load_npz(tmp_path / "ep.npz")
    np.testing.assert_array_equal(again.resonance_hz, arrays.resonance_hz)
    with pytest.raises(SchemaError, match="resonance_hz"):
        dataclasses.replace(arrays, resonance_hz=arrays.resonance_hz[:, 0]).check(features)
    with pytest.raises(SchemaError, match="resonance_hz"):
        dataclasses.replace(arrays, resonance_hz=-arrays.resonance_hz - 1).check(features)


def test_a_collected_episode_hears_the_resonance_in_the_recorded_sound_not_the_clean_one():
    """Through the phone chain, the stored resonance is the listener's on the chain's output (the windows
    the dataset stores), which differs from what it hears in the simulator's clean sound."""
    import ucmr_policy  # noqa: F401
    from data_tools.collect import CollectConfig, make_plan, run_episode
    from ucmr_policy.envs.pouring_env import PouringEnv

    env = PouringEnv(task="water", performer="human", image_size=32, action_mode="continuous", max_episode_steps=300)
    try:
        spec = make_plan(CollectConfig(demos=1, kinds=["demo"]), "water")[0]
        phone, _ = run_episode(env, spec, "phone")
        clean, _ = run_episode(env, spec, "clean")
    finally:
        env.close()
    assert phone.resonance_hz.shape == (len(phone), 1) and phone.resonance_hz.dtype == np.float32
    np.testing.assert_array_equal(phone.resonance_hz, resonance_hz_feature(phone.audio, SR))
    np.testing.assert_array_equal(clean.resonance_hz, resonance_hz_feature(clean.audio, SR))
    assert not np.array_equal(phone.resonance_hz, clean.resonance_hz)


def _page(tmp_path, resonance_hz: np.ndarray, audio: np.ndarray) -> str:
    from data_tools.inspect_html import write_episode_page

    t = len(resonance_hz)
    frames = np.zeros((t, 32, 32, 3), np.uint8)
    episode = {"episode_index": 0, "kind": "demo", "performer": "human"}
    labels = np.ones(t, np.int64)
    path = write_episode_page(
        tmp_path, episode, frames, audio, SR, [("labeler", labels)], {}, resonance_hz=resonance_hz
    )
    return path.read_text()


def _overlay_points(page: str) -> np.ndarray:
    """(x, y) pixel points of the resonance path on the page's spectrogram layer."""
    path = re.search(r'<svg id="resonance"[^>]*>\s*<path d="([^"]*)"', page)
    assert path, "no resonance overlay on the page"
    return np.array([[float(v) for v in p.split(",")] for p in re.findall(r"[ML]([\d.]+,[\d.]+)", path.group(1))])


def test_the_html_page_draws_the_resonance_where_the_spectrogram_shows_that_frequency(tmp_path):
    """A 3 kHz tone with resonance_hz = 3000 on its second half: the overlay's points lie on the
    spectrogram image's brightest row, start at the second half, and skip the zeros."""
    from PIL import Image

    from data_tools.inspect_html import SPECTROGRAM_PX

    t = 40
    time = np.arange(t * N) / SR
    audio = (0.3 * np.sin(2 * np.pi * 3000.0 * time)).astype(np.float32)
    resonance = np.where(np.arange(t) >= t // 2, 3000.0, 0.0).astype(np.float32)
    points = _overlay_points(_page(tmp_path, resonance, audio))
    assert len(points) == t // 2
    width, height = SPECTROGRAM_PX
    np.testing.assert_allclose(points[:, 0], (np.arange(t // 2, t) + 0.5) / t * width, atol=0.1)  # window middles
    image = np.asarray(Image.open(tmp_path / "episode_00000_spectrogram.png").convert("L"), float)
    assert image.shape[:2] == (height, width)
    brightest_row = int(np.argmax(image[:, width // 2 :].mean(axis=1)))
    assert np.all(np.abs(points[:, 1] - brightest_row) <= 1.5), (points[:3, 1], brightest_row)


def test_an_episode_where_no_resonance_is_heard_has_no_overlay(tmp_path):
    t = 10
    audio = np.zeros(t * N, np.float32)
    page = _page(tmp_path, np.zeros(t, np.float32), audio)
    assert 'id="resonance"' not in page
    heard = _page(tmp_path / "one", np.eye(1, t, 4, dtype=np.float32)[0] * 800.0, audio)
    assert len(_overlay_points(heard)) == 1  # one heard frame is one point
