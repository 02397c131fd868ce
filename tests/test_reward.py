"""The multimodal reward (paper Eq. 4) on simulated pours: it prefers a robot that pours like the demo."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from ucmr_policy.audio.formants import formant_features_batch
from ucmr_policy.constants import EPISODE_MACRO_STEPS, window_samples
from ucmr_policy.encoders import make_encoder
from ucmr_policy.envs.demonstrator import ScriptedPourer
from ucmr_policy.envs.pouring_env import PouringEnv
from ucmr_policy.rewards.multimodal import (
    DemoBank,
    MultimodalReward,
    MultimodalRewardConfig,
    RewardError,
    step_formants,
)

RESULTS = Path(__file__).resolve().parents[1] / "results"
SAMPLE_RATE = 16_000  # a lower rate keeps the formant work small; the reward does not depend on it


def record(performer: str, outcome: str | None, seed: int, hold: bool = False):
    """Frames (T, H, W, 3) and one audio window per frame of a scripted episode (continuous mode)."""
    env = PouringEnv(task="water", image_size=32, action_mode="continuous", sample_rate=SAMPLE_RATE)
    obs, _ = env.reset(seed=seed, options={"performer": performer})
    driver = ScriptedPourer(env, np.random.default_rng(seed), outcome or "success")
    frames, windows = [obs["pixels"]], [obs["audio"]]
    for _ in range(220):
        action = np.zeros(4) if hold else driver.act()
        obs, _, term, trunc, _ = env.step(action)
        frames.append(obs["pixels"])
        windows.append(obs["audio"])
        if term or trunc or (not hold and driver.done):
            break
    env.close()
    return np.stack(frames), np.stack(windows)


@pytest.fixture(scope="module")
def encoder():
    torch.manual_seed(0)
    return make_encoder("ucmr", backbone="resnet_small", image_size=32, feature_dim=64, proj_dim=64, pred_dim=16).eval()


def features(encoder, frames):
    with torch.no_grad():
        return encoder(torch.as_tensor(frames).permute(0, 3, 1, 2).contiguous()).numpy()


def robot_steps(encoder, frames, windows):
    """Cut an episode into the reward's 10 progress-aligned steps, as the macro-action env delivers them."""
    k = EPISODE_MACRO_STEPS
    points = np.round(np.arange(k + 1) / k * (len(frames) - 1)).astype(int)
    image = torch.as_tensor(features(encoder, frames[points[1:]]))
    per_window = formant_features_batch(windows, SAMPLE_RATE)
    width = int(np.diff(points).min())  # the same number of windows per step, ending at each point
    audio = np.stack([per_window[b - width + 1 : b + 1] for b in points[1:]])
    return image, audio, np.arange(1, k + 1)


@pytest.fixture(scope="module")
def episodes(encoder):
    demo = record("human", "success", seed=1)
    bank = DemoBank(
        image_features=[features(encoder, demo[0])], formants=[formant_features_batch(demo[1], SAMPLE_RATE)]
    )
    return {
        "bank": bank,
        "demo": robot_steps(encoder, *demo),
        "pour": robot_steps(encoder, *record("robot", "success", seed=2)),
        "spill": robot_steps(encoder, *record("robot", "spill", seed=3)),
        "nothing": robot_steps(encoder, *record("robot", None, seed=4, hold=True)),
    }


def episode_reward(reward, steps) -> float:
    return float(reward(*steps)[0].sum())


@pytest.mark.parametrize(
    ("variant", "center_image"),
    [("multimodal", False), ("multimodal", True), ("audio", False), ("image", True)],
)
def test_reward_is_highest_for_the_demo_itself_and_lower_for_spilling_or_doing_nothing(episodes, variant, center_image):
    """With this untrained encoder every raw feature cosine is near 1 (idle 4.95 vs pour 4.94 of 5 over
    10 steps), so the image-only term is checked centred: it is the centring that makes it rank."""
    reward = MultimodalReward(episodes["bank"], MultimodalRewardConfig(variant=variant, center_image=center_image))
    r = {name: episode_reward(reward, episodes[name]) for name in ("demo", "pour", "spill", "nothing")}
    w_audio, w_image = reward.cfg.weights
    assert r["demo"] == pytest.approx(10 * (w_audio + w_image), rel=1e-3)  # cosine 1 at every step
    assert r["pour"] > r["spill"] and r["pour"] > r["nothing"], r


def test_spilling_is_heard_pour_out_windows_score_below_pour_in(episodes):
    """The audio term alone tells a pour into the cup from one onto the table."""
    reward = MultimodalReward(episodes["bank"], MultimodalRewardConfig(variant="audio"))
    pour = reward(*episodes["pour"])[1]["audio_sim"]
    spill = reward(*episodes["spill"])[1]["audio_sim"]
    assert pour.max() > 0.8 and float(pour.mean()) > float(spill.mean()) + 0.2


def test_max_and_mean_combine_differently_over_two_demos(episodes):
    bank = episodes["bank"]
    other = DemoBank(bank.image_features * 2, [bank.formants[0], bank.formants[0][::-1].copy()])
    best = MultimodalReward(other, MultimodalRewardConfig(combine="max"))(*episodes["demo"])[0]
    mean = MultimodalReward(other, MultimodalRewardConfig(combine="mean"))(*episodes["demo"])[0]
    assert torch.all(best >= mean - 1e-6) and float((best - mean).max()) > 0.05


def test_time_alignment_compares_with_the_demo_at_the_same_second(episodes):
    progress = MultimodalReward(episodes["bank"], MultimodalRewardConfig(alignment="progress"))
    time = MultimodalReward(episodes["bank"], MultimodalRewardConfig(alignment="time"))
    length = len(episodes["bank"].image_features[0])
    assert torch.equal(progress.image_targets[-1, 0, 0], torch.as_tensor(episodes["bank"].image_features[0][-1]))
    expected = min(5 * 20, length - 1)  # step 5 ends 5 s = 100 frames in
    assert torch.equal(time.image_targets[4, 0, 0], torch.as_tensor(episodes["bank"].image_features[0][expected]))


def test_bad_reward_inputs_raise_one_clear_error(episodes):
    with pytest.raises(RewardError, match="no successful demonstration"):
        DemoBank([], [])
    with pytest.raises(RewardError, match="variant"):
        MultimodalReward(episodes["bank"], MultimodalRewardConfig(variant="smell"))
    reward = MultimodalReward(episodes["bank"])
    image, audio, steps = episodes["demo"]
    with pytest.raises(RewardError, match=r"\(B, 64\)"):
        reward(torch.zeros(10, 32), audio, steps)
    with pytest.raises(RewardError, match="step numbers"):
        reward(image, audio, steps + 1)
    with pytest.raises(RewardError, match="audio chunks"):
        step_formants(np.zeros((2, window_samples(SAMPLE_RATE) + 1)), SAMPLE_RATE)


def test_reward_selection_scores_rank_successes_by_auc():
    """The AUC of the reward-selection table is the chance a success out-scores a failure (ties half)."""
    from recipes.reward_landscape import auc, candidate_rewards

    scores = np.array([3.0, 1.0, 2.0, 2.0, 0.5])
    success = np.array([True, False, True, False, False])
    # successes 3.0 and 2.0 against failures 1.0, 2.0, 0.5: 5 wins and one tie out of 6 pairs
    assert auc(scores, success) == pytest.approx(5.5 / 6, abs=1e-4)
    assert auc(scores, np.zeros(5, bool)) is None
    grid = candidate_rewards(MultimodalRewardConfig())
    keys = {(c.alignment, c.window, c.center_image, c.combine, c.gamma_audio) for c in grid}
    assert len(keys) == len(grid) == 48 and all(c.gamma_audio + c.gamma_image == 1.0 for c in grid)


def test_alignment_window_takes_the_best_demo_frame_near_the_step(episodes):
    """A robot one step behind the demo scores higher with a window than without."""
    image, audio, steps = episodes["demo"]
    late = torch.cat([image[:1], image[:-1]])  # every frame one step late
    plain = MultimodalReward(episodes["bank"], MultimodalRewardConfig(variant="image"))
    windowed = MultimodalReward(episodes["bank"], MultimodalRewardConfig(variant="image", window=1.0))
    assert float(windowed(late, audio, steps)[0].sum()) > float(plain(late, audio, steps)[0].sum()) + 1e-3
    assert float(windowed(image, audio, steps)[0].sum()) == pytest.approx(float(plain(image, audio, steps)[0].sum()))


def test_the_landscape_scores_the_configured_reward_and_each_single_modal_variant(episodes):
    """Four recorded episodes: the demo and a robot pour succeed, a spill and doing nothing fail; the
    multimodal and audio-only rewards rank them so (the test above), so their AUC is 1."""
    from types import SimpleNamespace

    from recipes.reward_landscape import score_variants
    from ucmr_policy.rewards.multimodal import REWARD_VARIANTS

    names = {"demo": True, "pour": True, "spill": False, "nothing": False}
    width = min(episodes[n][1].shape[1] for n in names)  # the env gives every episode the same windows per step
    played = [{"features": episodes[n][0], "formants": episodes[n][1][:, -width:], "success": ok}
              for n, ok in names.items()]  # fmt: skip
    scores = score_variants(SimpleNamespace(reward=MultimodalRewardConfig()), episodes["bank"], played)
    assert set(scores) == set(REWARD_VARIANTS)
    assert scores["multimodal"]["auc"] == scores["audio"]["auc"] == 1.0
    assert all(s["successes_among_top_10"] == 2 for s in scores.values())  # 4 episodes: all in the top 10
    assert len({s["mean_reward_success"] for s in scores.values()}) == 3  # each variant is its own reward


def test_the_landscape_takes_the_beam_s_successes_for_its_own_task_and_target_and_refuses_another_target(tmp_path):
    from recipes.reward_landscape import searched_successes

    found = {"seed": 2, "success": {"actions": [4, 4, 3, 2, 4, 5, 0, 0, 0, 0]}}
    report = {"tasks": {"quantitative": {"target_ml": 100.0, "searches": [{"seed": 0, "success": None}, found]}}}
    path = tmp_path / "solvability_cpu.json"
    path.write_text(json.dumps(report))
    assert searched_successes(str(path), "quantitative", 100.0) == ([found["success"]["actions"]], [2])
    with pytest.raises(ValueError, match="searched quantitative for 100.0 ml; this env's target is 20.0 ml"):
        searched_successes(str(path), "quantitative", 20.0)
    with pytest.raises(ValueError, match="has no task 'sand'"):
        searched_successes(str(path), "sand", 100.0)


@pytest.mark.parametrize("path", sorted(RESULTS.glob("reward_landscape_*.json")), ids=lambda p: p.stem)
def test_each_committed_reward_landscape_is_its_json_rendered(path):
    from recipes.reward_landscape import markdown

    assert markdown(json.loads(path.read_text())) == path.with_suffix(".md").read_text()
