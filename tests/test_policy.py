"""The UCMR policy and its Self-BC PPO training loop, end to end on tiny simulated data.

Everything here runs the real env (32 px frames, 16 kHz audio), a random-init small encoder and a
tiny dataset of scripted demos, so each test takes seconds; the learning itself is tested on a toy
task in test_ppo.py.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from data_tools.collect import CollectConfig, collect_task
from data_tools.schema import SchemaError
from recipes import train_policy
from recipes.eval_policy import EvalPolicyConfig, PolicyPath, lerobot_eval_command, lerobot_eval_successes
from recipes.eval_policy import run as run_eval
from ucmr_policy.constants import EPISODE_MACRO_STEPS, MONITOR_SEEDS, REPORT_SEEDS, TRAINING_SEEDS, TRUTH_INFO_KEYS
from ucmr_policy.encoders import make_encoder
from ucmr_policy.envs.start_states import StartStateWrapper, set_start_states
from ucmr_policy.policies.ucmr import UCMRPolicy
from ucmr_policy.rl import evaluate as evaluate_module
from ucmr_policy.rl.acgd import CurriculumConfig
from ucmr_policy.rl.rollout import collect_episodes, images_of, states_of
from ucmr_policy.rl.self_bc import SelfBCConfig
from ucmr_policy.rl.train import (
    CHECKPOINT_DIR,
    POLICY_DIR,
    DemoDatasetConfig,
    PolicyEnvConfig,
    PolicyTrainConfig,
    ValidationConfig,
)

SAMPLE_RATE = 16_000
IMAGE_SIZE = 32
REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.filterwarnings("ignore:Cannot enable progress bars")


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    """A water dataset whose three demos are one success, one spill and one overpour."""
    root = tmp_path_factory.mktemp("policy_data")
    cfg = CollectConfig(
        root=str(root), demos=3, explore_episodes=1, aux_episodes=1, image_size=IMAGE_SIZE, explore_steps=12,
        aux_steps=8, sample_rate=SAMPLE_RATE, progress=False,
    )  # fmt: skip
    return Path(collect_task(cfg, "water")["root"])


@pytest.fixture(scope="module")
def encoder_dir(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    enc = make_encoder("ucmr", backbone="resnet_small", image_size=IMAGE_SIZE, feature_dim=32, proj_dim=32, pred_dim=8)
    path = tmp_path_factory.mktemp("encoder") / "encoder"
    enc.save_pretrained(path)
    return path


def tiny_config(encoder_dir: Path, demos: Path, out: Path, **kw) -> PolicyTrainConfig:
    base = dict(
        encoder_path=str(encoder_dir),
        dataset=DemoDatasetConfig(root=str(demos)),
        env=PolicyEnvConfig(image_size=IMAGE_SIZE, sample_rate=SAMPLE_RATE, num_envs=2),
        eval=ValidationConfig(every_episodes=4, episodes=2),
        self_bc=SelfBCConfig(start_episode=0, min_pool=4),  # Self-BC runs in the tiny run too
        episodes=8,
        rounds_per_iteration=2,
        output_dir=str(out),
        progress=False,
        tensorboard=False,
    )
    return PolicyTrainConfig(**{**base, **kw})


def final_state(out: Path) -> dict[str, torch.Tensor]:
    return load_file(str(out / CHECKPOINT_DIR / "state.safetensors"))


def assert_same_state(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for k in a:
        assert torch.equal(a[k], b[k]), k


def straight_and_resumed(encoder_dir: Path, demos: Path, tmp_path: Path, **kw) -> dict[str, torch.Tensor]:
    """Train `tmp_path/straight` in one go and `tmp_path/resumed` stopped after one iteration, then
    resumed; assert both end in the same state (weights, optimizers, pools, RNGs) and return it."""
    train_policy.train(tiny_config(encoder_dir, demos, tmp_path / "straight", **kw))
    resumed = tiny_config(encoder_dir, demos, tmp_path / "resumed", stop_after_iterations=1, **kw)
    train_policy.train(resumed)
    train_policy.train(dataclasses.replace(resumed, stop_after_iterations=None))
    a, b = final_state(tmp_path / "straight"), final_state(tmp_path / "resumed")
    assert_same_state(a, b)
    return a


def test_training_stopped_and_resumed_ends_with_the_same_weights(encoder_dir, demos, tmp_path, one_torch_thread):
    train_policy.train(tiny_config(encoder_dir, demos, tmp_path / "straight"))
    resumed = tiny_config(encoder_dir, demos, tmp_path / "resumed", stop_after_iterations=1)
    first = train_policy.train(resumed)
    assert first["iteration"] == 1
    second = train_policy.train(dataclasses.replace(resumed, stop_after_iterations=None))
    assert second["iteration"] == 2 and second["episodes"] == 8
    a, b = final_state(tmp_path / "straight"), final_state(tmp_path / "resumed")
    assert_same_state(a, b)  # policy, optimizer moments, Self-BC pool and RNG state
    assert any(k.startswith("optimizer.") for k in a) and "generator" in a
    metrics = [json.loads(line) for line in (tmp_path / "resumed" / "metrics.jsonl").read_text().splitlines()]
    assert [m["iteration"] for m in metrics] == [1, 2]
    assert [m["lr"] for m in metrics] == [resumed.ppo.lr, resumed.ppo.lr / 2]  # CleanRL's anneal, resumed too
    assert "self_bc_loss" in metrics[-1] or "self_bc_loss" in metrics[0]  # Self-BC trained at least once
    assert "val_success_rate" in metrics[0]


@pytest.mark.parametrize("method", ["gaifo", "acgd"])
def test_a_baseline_run_stopped_and_resumed_ends_with_the_same_weights(
    method, encoder_dir, demos, tmp_path, one_torch_thread
):
    """GAIfO's discriminator and ACGD's curriculum (difficulty, outcomes, start sampler) resume too."""
    kw = dict(method=method, curriculum=CurriculumConfig(window=2, success_image_sim=-1.0))
    a = straight_and_resumed(encoder_dir, demos, tmp_path, **kw)
    state = [json.loads((tmp_path / d / CHECKPOINT_DIR / "state.json").read_text()) for d in ("straight", "resumed")]
    assert state[0] == state[1]
    metrics = [json.loads(line) for line in (tmp_path / "resumed" / "metrics.jsonl").read_text().splitlines()]
    multimodal = [0.5 * m["audio_sim_mean"] + 0.5 * m["image_sim_mean"] for m in metrics]
    if method == "gaifo":
        assert any(k.startswith("gaifo.") for k in a) and "disc_loss" in metrics[0]
        # the policy was paid by the discriminator, not by the multimodal reward it still logs
        assert not np.allclose([m["reward_mean"] for m in metrics], multimodal)
    else:
        assert state[0]["curriculum"]["difficulty"] > 0  # every own-reward "success" raised it
        assert metrics[0]["demo_start_share"] == 1.0  # at difficulty 0 with no regular successes yet
        assert np.allclose([m["reward_mean"] for m in metrics], multimodal, atol=1e-5)


def test_an_end_to_end_policy_trains_its_cnn_and_resumes_exactly(encoder_dir, demos, tmp_path, one_torch_thread):
    """The simple-CNN baseline: PPO's and Self-BC's gradients reach the CNN; the run resumes exactly;
    the saved folder acts; the reward is still the frozen encoder's (reward = 0.5 audio + 0.5 image)."""
    kw = dict(policy_encoder="simple_cnn")
    a = straight_and_resumed(encoder_dir, demos, tmp_path, **kw)
    torch.manual_seed(0)  # what train() seeds before building the policy
    initial = train_policy.build_end_to_end_policy(IMAGE_SIZE).state_dict()
    assert not torch.equal(a["policy.encoder.convs.0.weight"], initial["encoder.convs.0.weight"])
    assert a["self_bc.features"].shape[-1] == 3 * IMAGE_SIZE * IMAGE_SIZE  # Self-BC clones on the frames too
    policy = UCMRPolicy.from_pretrained(str(tmp_path / "straight" / CHECKPOINT_DIR / POLICY_DIR))
    assert torch.equal(policy.state_dict()["encoder.convs.0.weight"], a["policy.encoder.convs.0.weight"])
    frames = torch.randint(0, 256, (3, 3, IMAGE_SIZE, IMAGE_SIZE), dtype=torch.uint8)
    assert policy.select_action({policy.config.image_key: frames}).shape == (3, policy.config.n_actions)
    m = json.loads((tmp_path / "straight" / "metrics.jsonl").read_text().splitlines()[0])
    assert m["reward_mean"] == pytest.approx(0.5 * m["audio_sim_mean"] + 0.5 * m["image_sim_mean"], abs=1e-5)


def test_the_multimodal_method_is_paid_what_its_reward_logs(encoder_dir, demos, tmp_path, one_torch_thread):
    """The control for the GAIfO check above: without a discriminator, reward = 0.5 audio + 0.5 image."""
    train_policy.train(tiny_config(encoder_dir, demos, tmp_path / "run", episodes=4))
    m = json.loads((tmp_path / "run" / "metrics.jsonl").read_text().splitlines()[0])
    assert m["reward_mean"] == pytest.approx(0.5 * m["audio_sim_mean"] + 0.5 * m["image_sim_mean"], abs=1e-5)


class WithoutTruth(gym.Wrapper):
    """Deletes the simulator's truth from every info and poisons the env's own reward."""

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        return obs, {k: v for k, v in info.items() if k not in TRUTH_INFO_KEYS}

    def step(self, action):
        obs, _, term, trunc, info = self.env.step(action)
        return obs, float("nan"), term, trunc, {k: v for k, v in info.items() if k not in TRUTH_INFO_KEYS}


def test_episodes_started_mid_way_count_their_steps_from_where_they_start(encoder_dir, demos, tmp_path):
    """ACGD's mid-demo starts: env 0 starts at step 8 of 10 (two left), env 1 at the beginning."""
    cfg = tiny_config(encoder_dir, demos, tmp_path / "unused")
    policy = train_policy.build_policy(str(encoder_dir))
    envs = train_policy.make_vector_env(cfg.env, cfg.max_steps, wrappers=(StartStateWrapper,))
    probe = gym.make(train_policy.TASK_ENV_IDS["water"], **_env_kwargs(cfg)).unwrapped
    probe.reset(seed=0)
    set_start_states(envs, [probe.pour_state(), None], elapsed_steps=[8, 0])

    def reward_fn(features, audio, step):  # as the real reward does, refuse steps outside the episode
        assert 1 <= step.min() and step.max() <= EPISODE_MACRO_STEPS, step
        return torch.as_tensor(step, dtype=torch.float32), {}

    batch = collect_episodes(
        envs, policy, reward_fn, [11, 12], EPISODE_MACRO_STEPS, torch.Generator().manual_seed(0), np.array([8, 0])
    )
    envs.close()
    assert batch.valid.sum(0).tolist() == [2, EPISODE_MACRO_STEPS]
    assert batch.rewards[:2, 0].tolist() == [9.0, 10.0]  # the reward's step numbers go on from step 8
    assert batch.elapsed[:2, 0].tolist() == pytest.approx([0.8, 0.9])  # and so does the critic's clock
    assert batch.dones[1, 0] == 1.0 and batch.dones[-1, 1] == 1.0


def test_training_never_reads_the_simulators_truth(encoder_dir, demos, tmp_path, one_torch_thread):
    """Same weights with the truth keys removed (and the env reward NaN): nothing in training reads them.

    Validation reads `is_success` by design (evaluation), so it is off in both runs.
    """
    runs = {}
    for name, wrappers in (("with", ()), ("without", (WithoutTruth,))):
        cfg = tiny_config(encoder_dir, demos, tmp_path / name, eval=ValidationConfig(episodes=0))
        train_policy.train(cfg, wrappers=wrappers)
        runs[name] = final_state(tmp_path / name)
    assert_same_state(runs["with"], runs["without"])


def test_same_step_autoreset_leaves_no_junk_transitions(encoder_dir, demos, tmp_path, one_torch_thread):
    """Every recorded step is a real step of its episode; the last reward sees the episode's last frame."""
    cfg = tiny_config(encoder_dir, demos, tmp_path / "unused")
    policy = train_policy.build_policy(str(encoder_dir))
    seen = []

    def reward_fn(features, audio, step):  # runs on the rollout's worker thread
        seen.append((features.clone(), audio.copy(), step.copy()))
        return torch.as_tensor(step, dtype=torch.float32), {}

    envs = train_policy.make_vector_env(cfg.env, cfg.max_steps)
    batch = collect_episodes(envs, policy, reward_fn, [11, 12], EPISODE_MACRO_STEPS, torch.Generator().manual_seed(0))
    envs.close()
    assert batch.valid.sum() == 2 * EPISODE_MACRO_STEPS and batch.dones.sum() == 2
    assert torch.equal(batch.dones[-1], torch.ones(2))
    # Each step's reward, computed while the envs ran on, lands on its own step.
    assert torch.equal(batch.rewards, torch.arange(1.0, EPISODE_MACRO_STEPS + 1)[:, None].expand(-1, 2))
    # The critic's clock: the action of step t was chosen with t / 10 of the episode gone.
    assert torch.equal(batch.elapsed[:, 0], torch.arange(EPISODE_MACRO_STEPS) / EPISODE_MACRO_STEPS)
    # Replay env 0's episode in a plain env: the same frames and sounds, step for step.
    env = gym.make(train_policy.TASK_ENV_IDS["water"], **_env_kwargs(cfg))
    obs, _ = env.reset(seed=11)

    def same(a, b):  # one image vs a batch of two: equal up to float summation order
        return torch.allclose(a, b, rtol=1e-4, atol=1e-6)

    assert same(policy.features(images_of({"pixels": obs["pixels"][None]}))[0], batch.features[0, 0])
    for t in range(EPISODE_MACRO_STEPS):
        obs, _, term, trunc, info = env.step(int(batch.actions[t, 0]))
        assert same(policy.features(images_of({"pixels": obs["pixels"][None]}))[0], seen[t][0][0])
        assert np.array_equal(info["audio_chunk"], seen[t][1][0])
    assert term or trunc
    env.close()


def _env_kwargs(cfg: PolicyTrainConfig) -> dict:
    return dict(
        performer="robot", image_size=cfg.env.image_size, sample_rate=cfg.env.sample_rate, action_mode="discrete"
    )


def test_the_critic_reads_the_episode_clock(encoder_dir):
    """Same features at the start and near the end of an episode get different values: the elapsed
    fraction reaches the critic (dropping the clock column makes them equal)."""
    policy = train_policy.build_policy(str(encoder_dir))
    features = torch.randn(3, policy.config.encoder_feature_dim)
    with torch.no_grad():
        early, late = policy.value(features, torch.zeros(3)), policy.value(features, torch.full((3,), 0.9))
    assert not torch.allclose(early, late)


CLOCKED = "features+clock+state"


def test_an_actor_on_the_clock_and_joints_trains_and_resumes_exactly(encoder_dir, demos, tmp_path, one_torch_thread):
    """`actor_inputs` features+clock+state: the rollout, the warm-up standardiser, PPO and the Self-BC
    pool all carry the wider input, and a stopped run resumes to the same weights."""
    state = straight_and_resumed(encoder_dir, demos, tmp_path, actor_inputs=CLOCKED)
    policy = UCMRPolicy.from_pretrained(tmp_path / "straight" / CHECKPOINT_DIR / POLICY_DIR)
    dim = policy.config.encoder_feature_dim + 1 + policy.config.state_dim
    assert policy.config.actor_inputs == CLOCKED and policy.input_dim == dim
    clock = policy.config.encoder_feature_dim  # the column after the features
    assert policy.standardizer.mean.shape == (dim,) and policy.standardizer.std[clock] > 0.1  # set from the clock
    assert state["self_bc.features"].shape[1:] == (dim,)  # the pool holds what the actor takes


def _clocked_policy(encoder_dir):
    policy = train_policy.build_policy(str(encoder_dir), CLOCKED)
    torch.manual_seed(3)
    for p in policy.actor.parameters():  # a policy whose choice depends on its inputs
        p.data.normal_()
    policy.standardizer.std[policy.config.encoder_feature_dim] = 0.05  # ... the clock's among them
    return policy


def test_the_clocked_actor_acts_alike_through_select_action_and_our_evaluation(encoder_dir, demos, tmp_path):
    """LeRobot's path (`reset`, then `select_action` once per step: the policy counts the clock) gives
    the actions our evaluation gives with the clock passed explicitly; the clock changes them."""
    policy = _clocked_policy(encoder_dir)
    cfg = tiny_config(encoder_dir, demos, tmp_path / "unused")
    envs = train_policy.make_vector_env(cfg.env, EPISODE_MACRO_STEPS)
    greedy = evaluate_module.greedy_actions(policy, envs, EPISODE_MACRO_STEPS)
    seeds = [5, 6]
    ours = []
    evaluate_module.evaluate(envs, lambda obs, t: ours.append(greedy(obs, t)) or ours[-1], seeds, EPISODE_MACRO_STEPS)
    obs, _ = envs.reset(seed=seeds)
    policy.reset()
    theirs = []
    for _ in range(len(ours)):
        batch = {"observation.image": images_of(obs).float() / 255, "observation.state": states_of(obs)}
        theirs.append(policy.select_action(batch).argmax(-1).numpy())
        obs, *_ = envs.step(theirs[-1])
    envs.close()
    np.testing.assert_array_equal(np.stack(ours), np.stack(theirs))
    frozen_clock = [
        policy.actor(policy.observe(images_of(obs), states_of(obs), torch.tensor(k / 10))).argmax(-1) for k in range(10)
    ]
    assert len({tuple(a.tolist()) for a in frozen_clock}) > 1  # the clock moves the choice: equality means something


def test_the_clocked_actor_refuses_inputs_without_its_joints(encoder_dir, tmp_path):
    policy = _clocked_policy(encoder_dir)
    images = torch.rand(2, 3, IMAGE_SIZE, IMAGE_SIZE)
    with pytest.raises(ValueError, match="needs the joints"):
        policy.observe(images)
    with pytest.raises(ValueError, match="observation.state"):
        policy.select_action({"observation.image": images})
    with pytest.raises(ValueError, match="frame_index"):
        unclocked = {"observation.image": images, "observation.state": torch.zeros(2, 7), "action": torch.eye(6)[:2]}
        policy.forward(unclocked)
    with pytest.raises(ValueError, match="3 values, the policy takes 7"):
        policy.observe(images, torch.zeros(2, 3), torch.zeros(2))
    with pytest.raises(ValueError, match="actor_inputs must be one of"):
        train_policy.build_policy(str(encoder_dir), "features+wishes")
    with pytest.raises(ValueError, match="actor_inputs 'features\\+clock\\+state' needs policy_encoder frozen"):
        tiny_config(encoder_dir, tmp_path, tmp_path / "x", actor_inputs=CLOCKED, policy_encoder="simple_cnn")


def test_a_vector_env_without_same_step_autoreset_is_refused(encoder_dir, demos, tmp_path):
    policy = train_policy.build_policy(str(encoder_dir))
    cfg = tiny_config(encoder_dir, demos, tmp_path / "unused")
    envs = gym.vector.SyncVectorEnv([lambda: gym.make(train_policy.TASK_ENV_IDS["water"], **_env_kwargs(cfg))])
    with pytest.raises(RuntimeError, match="SAME_STEP"):
        collect_episodes(envs, policy, lambda f, a, s: (torch.zeros(len(s)), {}), [0], 10, torch.Generator())
    envs.close()


@pytest.fixture(scope="module")
def saved_policy(encoder_dir, tmp_path_factory) -> Path:
    policy = train_policy.build_policy(str(encoder_dir))
    torch.manual_seed(1)
    for p in policy.actor.parameters():  # a policy whose choice depends on the image
        p.data.normal_()
    path = tmp_path_factory.mktemp("saved") / POLICY_DIR
    policy.save_folder(path)
    return path


def test_save_pretrained_then_from_pretrained_gives_identical_actions(encoder_dir, saved_policy):
    original = train_policy.build_policy(str(encoder_dir))
    original.load_state_dict(UCMRPolicy.from_pretrained(saved_policy).state_dict())
    loaded = UCMRPolicy.from_pretrained(saved_policy)
    images = torch.rand(16, 3, IMAGE_SIZE, IMAGE_SIZE)
    batch = {"observation.image": images}
    a, b = original.select_action(batch), loaded.select_action(batch)
    assert torch.equal(a, b) and a.shape == (16, 6) and torch.all(a.sum(-1) == 1)
    assert len(set(a.argmax(-1).tolist())) > 1  # not a constant policy, so equality means something
    assert (saved_policy / "policy_preprocessor.json").exists()


def test_lerobot_eval_runs_a_saved_policy_and_agrees_with_our_evaluation(saved_policy, tmp_path):
    """lerobot-eval loads the folder with no other flag than the env's sizes and runs its episodes.

    An untrained policy succeeds in neither evaluation, so the agreement here is weak; the trained
    policies of the committed CPU result are evaluated both ways on 100 episodes.
    """
    out = tmp_path / "lerobot_eval"
    env_cfg = PolicyEnvConfig(image_size=IMAGE_SIZE, sample_rate=SAMPLE_RATE, num_envs=2)
    cmd = lerobot_eval_command(saved_policy, env_cfg, 2, out)
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    theirs = lerobot_eval_successes(out)
    ours_cfg = EvalPolicyConfig(
        policy=PolicyPath(str(saved_policy)),
        env=env_cfg,
        n_episodes=2,
        rows=["policy"],
        out=str(tmp_path / "ours"),
    )
    ours = run_eval(ours_cfg)["rows"]["policy"]["per_episode"]
    first = REPORT_SEEDS.start  # the command passes the report range's first seed; ours defaults to it
    assert [e["seed"] for e in ours] == [first, first + 1]
    assert theirs == [e["success"] for e in ours]


def test_a_run_saved_under_another_config_is_refused_on_resume_even_where_a_field_is_only_missing(
    encoder_dir, demos, tmp_path, one_torch_thread
):
    """No migration shims: a saved config that lacks a field (written before it existed) is another config."""
    out = tmp_path / "old_run"
    constant = dataclasses.replace(PolicyTrainConfig().ppo, anneal_lr=False)
    train_policy.train(tiny_config(encoder_dir, demos, out, episodes=4, ppo=constant))
    assert train_policy.train(tiny_config(encoder_dir, demos, out, episodes=4, ppo=constant))["iteration"] == 1
    saved = json.loads((out / "train_config.json").read_text())
    del saved["ppo"]["anneal_lr"]  # as written before the field was added
    (out / "train_config.json").write_text(json.dumps(saved))
    with pytest.raises(ValueError, match="another config"):
        train_policy.train(tiny_config(encoder_dir, demos, out, episodes=4, ppo=constant))


def test_bad_inputs_fail_before_training_and_touch_nothing(encoder_dir, demos, tmp_path, one_torch_thread):
    out = tmp_path / "run"
    train_policy.train(tiny_config(encoder_dir, demos, out, episodes=4))
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ValueError, match="another config"):
        train_policy.train(tiny_config(encoder_dir, demos, out, episodes=4, seed=1))
    assert before == {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}

    with pytest.raises(ValueError, match="reward.variant"):
        tiny_config(encoder_dir, demos, out, reward=dataclasses.replace(PolicyTrainConfig().reward, variant="x"))

    no_success = tmp_path / "no_success"
    cfg = CollectConfig(
        root=str(no_success), demos=1, success_fraction=0.0, failure_outcomes=["spill"], explore_episodes=1,
        aux_episodes=1, image_size=IMAGE_SIZE, explore_steps=12, aux_steps=8, sample_rate=SAMPLE_RATE, progress=False,
    )  # fmt: skip
    root = Path(collect_task(cfg, "water")["root"])
    with pytest.raises(SchemaError, match="no human demonstration recorded as successful"):
        train_policy.train(tiny_config(encoder_dir, root, tmp_path / "x"))

    wrong_rate = tiny_config(encoder_dir, demos, tmp_path / "y", env=PolicyEnvConfig(image_size=IMAGE_SIZE, num_envs=2))
    with pytest.raises(SchemaError, match="16000 Hz but the robot hears 48000 Hz"):
        train_policy.train(wrong_rate)

    cfg = tiny_config(encoder_dir, demos, tmp_path / "z")
    policy = train_policy.build_policy(str(encoder_dir))
    reward = train_policy.build_reward(cfg, policy)
    reward.feature_dim = 16
    with pytest.raises(ValueError, match="16-d but the policy's encoder gives 32-d"):
        train_policy.PolicyTrainer(cfg, policy, reward, lambda: None)
    assert not (tmp_path / "x").exists() and not (tmp_path / "z").exists()


def test_the_cli_rejects_an_unknown_key_in_one_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "recipes.train_policy", "--no_such_key=1"],
        capture_output=True, text=True, cwd=REPO, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 2 and "no_such_key" in proc.stderr and "Traceback" not in proc.stderr


def test_policy_config_files_parse(tmp_path):
    from data_tools.cli import parse_config

    cpu, paper = (
        parse_config(PolicyTrainConfig, ["--config_path", str(REPO / f"recipes/configs/policy_{scale}.yaml")])
        for scale in ("cpu", "paper")
    )
    assert cpu.ppo.gamma == paper.ppo.gamma == 0.99 and paper.ppo.lr == 1e-4  # the paper's values
    assert cpu.ppo.lr == 1e-3  # chosen on validation for the 2,000-episode CPU budget (docs/policy.md)
    assert cpu.ppo.ent_coef == 0.05 and paper.ppo.ent_coef == 0.01  # CPU: validation pilots; paper: CleanRL
    assert not cpu.ppo.anneal_lr and paper.ppo.anneal_lr  # CPU: what its committed result ran; paper: CleanRL
    assert paper.episodes == 10_000 and paper.self_bc.start_episode == 5000 and paper.self_bc.min_pool == 1000


def test_policy_results_recipe_trains_evaluates_and_writes_table_and_curve(encoder_dir, demos, tmp_path):
    """The one-command Self-BC ablation at a tiny scale: every run trained, tested, tabulated, plotted."""
    from recipes.policy_results import PolicyResultsConfig
    from recipes.policy_results import run as run_results

    tiny = [
        "--episodes=8", "--rounds_per_iteration=2", "--env.num_envs=2", f"--env.image_size={IMAGE_SIZE}",
        f"--env.sample_rate={SAMPLE_RATE}", "--eval.every_episodes=4", "--eval.episodes=2", "--warmup_episodes=2",
        "--self_bc.start_episode=0", "--self_bc.min_pool=4", "--tensorboard=false",
    ]  # fmt: skip
    cfg = PolicyResultsConfig(
        encoder_path=str(encoder_dir),
        dataset_root=str(demos),
        seeds=[0],
        train_overrides=tiny,
        runs_dir=str(tmp_path / "runs"),
        n_test_episodes=2,
        out=str(tmp_path / "results" / "ablation"),
    )
    results = run_results(cfg, argv=["--seeds=[0]"])
    assert set(results["runs"]) == {"self_bc", "no_self_bc"}
    for runs in results["runs"].values():
        assert len(runs) == 1 and [h["episodes"] for h in runs[0]["history"]] == [4, 8]  # validation points
    assert set(results["floor_ceiling"]) == {"random", "scripted"}
    assert results["lerobot_eval"]["episodes_agreeing"] == "2/2"
    table = (tmp_path / "results" / "ablation.md").read_text()
    assert "| self_bc |" in table and "| scripted | 100.0 |" in table and "86.73" in table
    assert "reward_mean" in results["runs"]["self_bc"][0]["last_iteration"] and "Last training iteration" in table
    assert (tmp_path / "results" / "ablation.png").stat().st_size > 1000
    again = run_results(cfg, argv=["--seeds=[0]"])  # rerun: nothing retrained, the same numbers back
    assert again["runs"]["self_bc"][0]["test"] == results["runs"]["self_bc"][0]["test"]
    # docs/protocol.md: which seeds played what, and each write of report numbers is one more look
    ranges = results["seed_ranges"]
    assert ranges["report"][0] in REPORT_SEEDS and ranges["monitor"][0] in MONITOR_SEEDS
    assert ranges["training"][0] in TRAINING_SEEDS
    assert (results["report_looks"], again["report_looks"]) == (1, 2) and "look 1 at them" in table
    assert "look 2 at them" in (tmp_path / "results" / "ablation.md").read_text()
    assert json.loads((tmp_path / "results" / "report_looks.json").read_text()) == {"ablation": 2}


@pytest.mark.parametrize("fraction", [0.1, 1.0])
def test_the_scripted_ceiling_pours_to_the_run_s_own_quantitative_target(fraction):
    """The ceiling row of a quantitative run at another target than the task's default 50 % (100 ml)."""
    from recipes.eval_policy import scripted_episodes

    env = PolicyEnvConfig(task="quantitative", image_size=IMAGE_SIZE, sample_rate=SAMPLE_RATE, target_fraction=fraction)
    (episode,) = scripted_episodes(EvalPolicyConfig(env=env, rows=["scripted"]), seeds=[1000])
    assert episode["success"] and abs(episode["in_target_ml"] - 200 * fraction) <= 5.0
