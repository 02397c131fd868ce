"""The listening audio term (`reward.audio_term=listening`): it pays a robot whose cup sounds as full as the
demos' did, above one that does not pour and one whose stream is heard on the table, from sound alone."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from ucmr_policy.audio.listener import listen
from ucmr_policy.constants import DEFAULT_CUP, EPISODE_MACRO_STEPS, TRUTH_INFO_KEYS
from ucmr_policy.envs.demonstrator import ScriptedPourer
from ucmr_policy.envs.pouring_env import PouringEnv
from ucmr_policy.physics import air_column_m, air_column_resonances
from ucmr_policy.rewards.listening import CupGeometry, EpisodeHearing, StepHearing, fill_fractions
from ucmr_policy.rewards.multimodal import DemoBank, MultimodalReward, MultimodalRewardConfig, RewardError

PACKAGE = Path(__file__).resolve().parents[1] / "ucmr_policy"
SAMPLE_RATE = 48_000
CUP = CupGeometry.of(DEFAULT_CUP)
STEPS = np.arange(1, EPISODE_MACRO_STEPS + 1)
LISTENING = MultimodalRewardConfig(variant="audio", audio_term="listening", gamma_audio=1.0)


def resonance_of(fill_ml: np.ndarray, cup: CupGeometry = CUP) -> np.ndarray:
    """The first air-column mode a cup holding `fill_ml` sounds (the physics the listener inverts)."""
    return np.array([air_column_resonances(air_column_m(v, cup.radius_m, cup.height_m), cup.radius_m, 1)[0]
                     for v in fill_ml])  # fmt: skip


def constructed_bank(final_fraction: float = 0.6, frames: int = 160, cup: CupGeometry = CUP) -> DemoBank:
    """One demo whose cup is heard filling steadily to `final_fraction` (silent for its first 10 frames)."""
    fill = np.clip(np.linspace(-0.1, 1.0, frames), 0, 1) * final_fraction * cup.capacity_ml
    hz = np.where(np.arange(frames) < 10, 0.0, resonance_of(fill, cup))
    return DemoBank(
        image_features=[np.ones((frames, 4), np.float32)],
        formants=[np.ones((frames, 10), np.float32)],
        resonance_hz=[hz.astype(np.float32)],
        cups=[cup],
    )


def listening_return(reward: MultimodalReward, fill: np.ndarray, pour_out: float = 0.0) -> float:
    heard = StepHearing(np.asarray(fill, float), np.full(len(STEPS), pour_out, float))
    return float(reward(torch.ones(len(STEPS), 4), None, STEPS, heard=heard)[0].sum())


def test_a_robot_filling_like_the_demo_is_paid_above_one_that_never_pours_or_is_heard_spilling():
    bank = constructed_bank()
    reward = MultimodalReward(bank, LISTENING)
    demo_fill = bank.fill_fractions()[0]
    follows = demo_fill[np.round(STEPS / EPISODE_MACRO_STEPS * (len(demo_fill) - 1)).astype(int)]
    r_follow = listening_return(reward, follows)
    r_nothing = listening_return(reward, np.zeros(len(STEPS)))
    r_spill = listening_return(reward, follows * 0.3, pour_out=0.6)  # most of the stream heard on the table
    assert r_follow == pytest.approx(len(STEPS), abs=0.05)  # the demo's own fill at every aligned moment
    assert r_follow > r_nothing + 1.0 and r_follow > r_spill + 1.0, (r_follow, r_nothing, r_spill)
    # the same fill with pour-out heard is paid pour_out_penalty x the share less per step
    assert listening_return(reward, follows, 0.5) == pytest.approx(r_follow - 0.5 * len(STEPS), abs=1e-4)


def test_fills_compare_as_fractions_of_each_cup_so_a_demo_in_another_cup_teaches_this_one():
    other = CupGeometry.of("green_wide")
    assert abs(other.capacity_ml - CUP.capacity_ml) > 20
    same = MultimodalReward(constructed_bank(cup=CUP), LISTENING).fill_targets
    wide = MultimodalReward(constructed_bank(cup=other), LISTENING).fill_targets
    assert torch.allclose(same, wide, atol=0.03) and float(same[-1, 0]) == pytest.approx(0.6, abs=0.03)


def test_the_final_target_compares_every_step_with_the_demo_s_end():
    reward = MultimodalReward(constructed_bank(), dataclasses.replace(LISTENING, listening_target="final"))
    assert torch.allclose(reward.fill_targets, reward.fill_targets[-1:].expand_as(reward.fill_targets))
    assert listening_return(reward, np.full(len(STEPS), 0.6)) > listening_return(reward, np.linspace(0, 0.6, 10))


def test_scaled_by_the_demo_s_pour_doing_nothing_at_a_small_target_earns_nothing():
    """At 10 % of the cup, the cup-scaled term pays a robot that never pours 0.9 a step (a pour is worth
    a tenth more); scaled by what the demo poured, not pouring is paid 0 and the demo's pour 1."""
    bank = constructed_bank(final_fraction=0.1)
    final = dataclasses.replace(LISTENING, listening_target="final")
    by_cup = MultimodalReward(bank, final)
    by_pour = MultimodalReward(bank, dataclasses.replace(final, listening_scale="demo_fill"))
    nothing, target = np.zeros(len(STEPS)), np.full(len(STEPS), 0.1)
    assert listening_return(by_cup, nothing) == pytest.approx(0.9 * len(STEPS), abs=0.3)
    assert listening_return(by_pour, nothing) == pytest.approx(0.0, abs=0.3)
    assert listening_return(by_pour, target) == pytest.approx(len(STEPS), abs=0.3)
    # an overfilled cup costs at most twice the demo's pour: the term floors at -1 a step
    assert listening_return(by_pour, np.full(len(STEPS), 0.9)) == pytest.approx(-len(STEPS), abs=1e-4)
    assert listening_return(by_cup, np.full(len(STEPS), 0.9)) == pytest.approx(0.2 * len(STEPS), abs=0.3)


def test_hearing_an_episode_step_by_step_gives_what_listening_to_all_of_it_gives():
    """The listener keeps its state across steps: each step's fill is the whole recording's at that point."""
    rng = np.random.default_rng(0)
    n, width = 2400, 20
    t = np.arange(10 * width * n) / SAMPLE_RATE
    tone = np.sin(2 * np.pi * np.cumsum(np.linspace(1200.0, 2400.0, len(t))) / SAMPLE_RATE)
    tone[: width * n] = 0.0  # a quiet first step: the listener's level is heard above the quietest stretch
    audio = (0.05 * tone + 0.001 * rng.standard_normal(len(t))).astype(np.float32)
    hearing = EpisodeHearing(1, SAMPLE_RATE, CUP)
    stepwise = [hearing.hear(chunk[None]).fill_fraction[0] for chunk in audio.reshape(10, width * n)]
    whole = fill_fractions(listen(audio.reshape(-1, n), SAMPLE_RATE).resonance_hz, CUP)
    assert np.allclose(stepwise, whole[width - 1 :: width], atol=1e-6)
    assert stepwise[-1] > stepwise[3] + 0.1  # the rising tone sounds like a filling cup


def record(outcome: str | None, seed: int, performer: str = "robot"):
    """One audio window per frame of a scripted episode; None: the kettle held still (never pours)."""
    env = PouringEnv(task="water", image_size=32, action_mode="continuous", sample_rate=SAMPLE_RATE)
    obs, _ = env.reset(seed=seed, options={"performer": performer})
    driver = ScriptedPourer(env, np.random.default_rng(seed), outcome or "success")
    windows = [obs["audio"]]
    for _ in range(220):
        obs, _, term, trunc, _ = env.step(np.zeros(4) if outcome is None else driver.act())
        windows.append(obs["audio"])
        if term or trunc or (outcome is not None and driver.done):
            break
    env.close()
    return np.stack(windows)


def heard_steps(windows: np.ndarray) -> StepHearing:
    """An episode cut into the reward's 10 steps of equal length and heard step by step, in order."""
    width = len(windows) // EPISODE_MACRO_STEPS
    hearing = EpisodeHearing(1, SAMPLE_RATE, CUP)
    steps = [hearing.hear(windows[k * width : (k + 1) * width].reshape(1, -1)) for k in range(EPISODE_MACRO_STEPS)]
    return StepHearing(
        np.concatenate([s.fill_fraction for s in steps]), np.concatenate([s.pour_out_share for s in steps])
    )


@pytest.fixture(scope="module")
def simulated():
    demo = record("success", seed=1, performer="human")
    bank = DemoBank(
        image_features=[np.ones((len(demo), 4), np.float32)],
        formants=[np.ones((len(demo), 10), np.float32)],
        resonance_hz=[listen(demo, SAMPLE_RATE).resonance_hz],
        cups=[CUP],
    )
    return bank, {name: heard_steps(record(outcome, seed)) for name, outcome, seed in
                  (("pour", "success", 2), ("spill", "spill", 3), ("nothing", None, 4))}  # fmt: skip


def test_on_simulated_pours_the_listening_term_ranks_a_pour_above_a_spill_and_doing_nothing(simulated):
    bank, robot = simulated
    reward = MultimodalReward(bank, LISTENING)
    paid = {name: float(reward(torch.ones(10, 4), None, STEPS, heard=h)[0].sum()) for name, h in robot.items()}
    assert paid["pour"] > paid["spill"] and paid["pour"] > paid["nothing"], paid
    assert robot["pour"].fill_fraction[-1] > robot["nothing"].fill_fraction[-1] + 0.1, robot


def test_the_listening_term_needs_the_demos_resonance_and_what_the_robot_heard():
    plain = DemoBank([np.ones((20, 4), np.float32)], [np.ones((20, 10), np.float32)])
    with pytest.raises(RewardError, match="resonance"):
        MultimodalReward(plain, LISTENING)
    with pytest.raises(RewardError, match="come together"):
        DemoBank(plain.image_features, plain.formants, resonance_hz=[np.zeros(20)])
    with pytest.raises(RewardError, match="one value per frame"):
        DemoBank(plain.image_features, plain.formants, resonance_hz=[np.zeros(19)], cups=[CUP])
    with pytest.raises(RewardError, match="heard"):
        MultimodalReward(constructed_bank(), LISTENING)(torch.ones(10, 4), None, STEPS)


def test_the_reward_config_lists_every_problem_at_once():
    problems = MultimodalRewardConfig(
        audio_term="smell", listening_target="soon", pour_out_penalty=-1.0, listening_scale="litres"
    ).problems()
    assert len(problems) == 4
    for name in ("audio_term", "listening_target", "pour_out_penalty", "listening_scale"):
        assert sum(f"reward.{name}" in p for p in problems) == 1, problems


def test_the_policy_config_takes_the_listening_term_as_an_override_and_records_it_only_then():
    from data_tools import cli
    from ucmr_policy.rl.train import LISTENING_FIELDS, PolicyTrainConfig

    def parsed(*overrides):
        return cli.parse_config(PolicyTrainConfig, ["--config_path=recipes/configs/policy_cpu.yaml", *overrides])

    paper = parsed()
    listening = parsed("--reward.audio_term=listening", "--reward.pour_out_penalty=0.5")
    assert paper.reward.audio_term == "formants" and listening.reward.audio_term == "listening"
    assert not set(LISTENING_FIELDS) & set(paper.computing_fields()["reward"])
    assert listening.computing_fields()["reward"]["pour_out_penalty"] == 0.5
    with pytest.raises(ValueError, match="reward.audio_term"):
        parsed("--reward.audio_term=smell")


@pytest.mark.parametrize(
    "module",
    ["rewards/multimodal.py", "rewards/listening.py", "audio/listener.py", "audio/labeler.py", "audio/resonance.py"],
)
def test_the_reward_never_names_the_simulator_s_truth(module):
    """The fill comes from sound: no reward module, nor the listener or the labeler, names a truth key."""
    source = (PACKAGE / module).read_text(encoding="utf-8")
    assert [key for key in TRUTH_INFO_KEYS if key in source] == []


def test_the_landscape_scores_each_term_alone_and_together():
    """Two successes that fill like the demo, two failures (one never pours, one heard spilling): the
    listening term alone ranks them perfectly, the image term (identical frames) cannot."""
    from types import SimpleNamespace

    from recipes.reward_landscape import AUDIO_TERM_ROWS, markdown, score_audio_terms

    bank = constructed_bank()
    follows = bank.fill_fractions()[0][np.round(STEPS / 10 * 159).astype(int)]
    played = [{"features": torch.ones(10, 4), "formants": np.ones((10, 20, 10)), "heard_fill": fill,
               "pour_out_share": np.full(10, share), "success": ok}
              for fill, share, ok in ((follows, 0.0, True), (follows * 0.95, 0.0, True), (follows * 0, 0.0, False),
                                      (follows, 0.7, False))]  # fmt: skip
    rows = score_audio_terms(SimpleNamespace(reward=MultimodalRewardConfig()), bank, played)
    assert {r["terms"] for r in rows} == {t for t, _, _ in AUDIO_TERM_ROWS}
    by = {(r["terms"], r["listening_target"], r["alignment"], r["pour_out_penalty"]): r["auc"] for r in rows}
    assert by[("listening", "aligned", "progress", 1.0)] == 1.0
    assert by[("image", None, "progress", None)] == 0.5
    assert by[("listening", "aligned", "progress", 0.0)] < 1.0  # without the penalty the spill pays as a pour
    assert "| listening + image | final | time | 1.0 |" in markdown_rows(markdown, rows)


def markdown_rows(markdown, rows) -> str:
    summary = {"command": "x", "random_success": "0/0", "fixed_success_by_sequence": {}, "rewards": [],
               "audio_terms": rows}  # fmt: skip
    return markdown(summary)


def test_a_policy_trains_on_the_listening_reward_and_is_paid_what_it_logs(tmp_path):
    """End to end: demos collected with their resonance, a tiny run with reward.audio_term=listening (one
    listener per env across each rollout's episode); reward = 0.5 listening + 0.5 image, as logged."""
    import json

    from data_tools.collect import CollectConfig, collect_task
    from recipes import train_policy
    from ucmr_policy.encoders import make_encoder
    from ucmr_policy.rl.train import DemoDatasetConfig, PolicyEnvConfig, PolicyTrainConfig, ValidationConfig

    collect = CollectConfig(root=str(tmp_path / "data"), demos=3, explore_episodes=1, aux_episodes=1, image_size=32,
                            explore_steps=12, aux_steps=8, progress=False)  # fmt: skip
    root = collect_task(collect, "water")["root"]
    torch.manual_seed(0)
    encoder = tmp_path / "encoder"
    sizes = dict(backbone="resnet_small", image_size=32, feature_dim=32, proj_dim=32, pred_dim=8)
    make_encoder("ucmr", **sizes).save_pretrained(encoder)
    cfg = PolicyTrainConfig(
        encoder_path=str(encoder), dataset=DemoDatasetConfig(root=str(root)),
        env=PolicyEnvConfig(image_size=32, num_envs=2), eval=ValidationConfig(every_episodes=4, episodes=0),
        reward=MultimodalRewardConfig(audio_term="listening"), episodes=4, rounds_per_iteration=2,
        output_dir=str(tmp_path / "run"), progress=False, tensorboard=False, warmup_episodes=0,
    )  # fmt: skip
    train_policy.train(cfg)
    m = json.loads((tmp_path / "run" / "metrics.jsonl").read_text().splitlines()[0])
    assert m["reward_mean"] == pytest.approx(0.5 * m["audio_sim_mean"] + 0.5 * m["image_sim_mean"], abs=1e-5)
    assert 0.0 <= m["heard_fill_mean"] <= 1.0 and "pour_out_share_mean" in m
    assert json.loads((tmp_path / "run" / "train_config.json").read_text())["reward"]["audio_term"] == "listening"
