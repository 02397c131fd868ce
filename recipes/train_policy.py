"""Train the UCMR policy: Self-BC PPO with the multimodal reward against successful human demos.

    ucmr-train-policy --config_path recipes/configs/policy_cpu.yaml \
        --encoder_path outputs/encoder_cpu/encoder --dataset.root outputs/datasets/cpu/water
    ucmr-train-policy --config_path recipes/configs/policy_paper.yaml --encoder_path ... --dataset.root ...

Rerunning the same command resumes from `<output_dir>/checkpoint` (a changed config is refused).
The trained policy is a LeRobot folder, `<output_dir>/checkpoint/policy`, that
`lerobot-eval --policy.path=... --env.type=ucmr` and `ucmr-eval-policy` load.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import json
import logging
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from ucmr_policy.constants import ENV_NAMESPACE, ENV_TASKS, EPISODE_MACRO_STEPS
from ucmr_policy.envs.start_states import StartStateWrapper
from ucmr_policy.rewards.gaifo import GAIfOReward
from ucmr_policy.rewards.multimodal import DemoBank, MultimodalReward
from ucmr_policy.rl.train import PolicyEnvConfig, PolicyTrainConfig, PolicyTrainer

logger = logging.getLogger("ucmr-train-policy")
TASK_ENV_IDS = {task: f"{ENV_NAMESPACE}/{name}" for name, task in ENV_TASKS.items()}


def make_vector_env(
    env: PolicyEnvConfig, max_steps: int = EPISODE_MACRO_STEPS, action_mode: str = "discrete", wrappers=()
):
    """The training envs: robot performer, same-step autoreset (see `ucmr_policy.rl.rollout`)."""
    from gymnasium.vector import AutoresetMode

    kwargs = {
        **env.env_kwargs(),
        "performer": "robot",
        "action_mode": action_mode,
        "render_mode": "rgb_array",
        "max_episode_steps": max_steps,
    }
    env_id = TASK_ENV_IDS[env.task]

    def one():
        single = gym.make(env_id, disable_env_checker=True, **kwargs)
        for wrap in wrappers:
            single = wrap(single)
        return single

    fns = [one for _ in range(env.num_envs)]
    if env.vector == "async":
        return gym.vector.AsyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP, context="forkserver")
    return gym.vector.SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP)


def build_policy(encoder_path: str, actor_inputs: str = "features", clock_steps: int = EPISODE_MACRO_STEPS):
    """A fresh UCMR policy around the saved encoder (architecture from its config, weights copied in),
    whose actor takes `actor_inputs` (with the clock: steps counted against `clock_steps`)."""
    from ucmr_policy.encoders import make_encoder
    from ucmr_policy.policies.ucmr import UCMRConfig, UCMRPolicy

    encoder = make_encoder("ucmr", path=encoder_path)
    ec = encoder.config
    config = UCMRConfig(
        encoder_type="ucmr",
        encoder_backbone=ec.backbone,
        encoder_image_size=ec.image_size,
        encoder_feature_dim=ec.feature_dim,
        encoder_proj_dim=ec.proj_dim,
        encoder_pred_dim=ec.pred_dim,
        encoder_source=str(encoder_path),
        actor_inputs=actor_inputs,
        clock_steps=clock_steps,
        device="cpu",
    )
    config.default_features((3, ec.image_size, ec.image_size))
    policy = UCMRPolicy(config)
    policy.load_encoder_weights(encoder)
    policy.eval()
    return policy


SIMPLE_CNN_MIN_SIZE = 36  # the smallest input its three convolutions (8/4, 4/2, 3/1) leave a map of


def build_end_to_end_policy(image_size: int):
    """A fresh policy on a randomly initialised simple CNN that trains with the actor and critic."""
    from ucmr_policy.constants import ENCODER_FEATURE_DIM
    from ucmr_policy.policies.ucmr import UCMRConfig, UCMRPolicy

    config = UCMRConfig(
        encoder_type="simple_cnn",
        encoder_image_size=max(image_size, SIMPLE_CNN_MIN_SIZE),  # smaller frames are upsampled to it
        encoder_feature_dim=ENCODER_FEATURE_DIM,
        train_encoder=True,
        device="cpu",
    )
    config.default_features((3, image_size, image_size))
    return UCMRPolicy(config).eval()


def encode_frames(encode_images, batch_size: int = 256):
    """(T, H, W, 3) uint8 frames -> (T, D) features through `encode_images` ((B, 3, H, W) -> (B, D))."""

    def encode(frames: np.ndarray) -> np.ndarray:
        out = []
        with torch.no_grad():
            for i in range(0, len(frames), batch_size):
                images = torch.as_tensor(frames[i : i + batch_size]).permute(0, 3, 1, 2).contiguous()
                out.append(encode_images(images).numpy())
        return np.concatenate(out)

    return encode


def build_demo_bank(cfg: PolicyTrainConfig, encode_images, with_resonance: bool | None = None) -> DemoBank:
    """Features and formants of the dataset's successful human demos, through `encode_images` (a
    frozen policy's `features`, or the reward encoder of an end-to-end policy); their resonance and
    cups too where the listening audio term is configured (or `with_resonance` asks)."""
    from data_tools.policy_data import load_demo_bank

    if with_resonance is None:
        with_resonance = cfg.reward.audio_term == "listening"

    bank = load_demo_bank(
        cfg.dataset.root,
        cfg.dataset.repo_id,
        encode=encode_frames(encode_images),
        image_size=cfg.env.image_size,
        sample_rate=cfg.env.sample_rate,
        target_fraction=cfg.env.target_fraction,
        with_resonance=with_resonance,
    )
    logger.info("reward against %d successful human demos", len(bank.image_features))
    return bank


def build_reward(cfg: PolicyTrainConfig, policy) -> MultimodalReward:
    return MultimodalReward(build_demo_bank(cfg, policy.features), cfg.reward)


def build_method(cfg: PolicyTrainConfig, bank: DemoBank) -> dict:
    """What the baseline methods add to the trainer: GAIfO's discriminator, ACGD's demo start states."""
    if cfg.method == "gaifo":
        return {"gaifo": GAIfOReward(bank.image_features, cfg.gaifo, seed=cfg.seed)}
    if cfg.method == "acgd":
        from data_tools.policy_data import load_demo_start_states

        states = load_demo_start_states(cfg.dataset.root, cfg.dataset.repo_id, cfg.env.target_fraction)
        logger.info("ACGD starts along %d successful demos (%d frames)", len(states), sum(map(len, states)))
        return {"demo_states": states}
    return {}


def check_inputs(cfg: PolicyTrainConfig) -> None:
    problems = []
    if not cfg.encoder_path:
        problems.append("--encoder_path is required (a saved UCMR encoder)")
    elif not Path(cfg.encoder_path).exists():
        problems.append(f"encoder_path {cfg.encoder_path} does not exist")
    if not (cfg.dataset.root or cfg.dataset.repo_id):
        problems.append("--dataset.root (or --dataset.repo_id) is required: the human demonstrations")
    if problems:
        raise cli.ConfigError("; ".join(problems))


def train(cfg: PolicyTrainConfig, wrappers=()) -> dict:
    check_inputs(cfg)
    torch.set_num_threads(1)
    torch.manual_seed(cfg.seed)  # the actor's and critic's initial weights
    extra = {}
    if cfg.policy_encoder == "frozen":
        policy = build_policy(cfg.encoder_path, cfg.actor_inputs, cfg.max_steps)
        bank = build_demo_bank(cfg, policy.features)
    else:  # end to end: the policy's CNN trains; the reward (and demo bank) see through the frozen encoder
        from ucmr_policy.encoders import make_encoder

        policy = build_end_to_end_policy(cfg.env.image_size)
        reward_encoder = make_encoder("ucmr", path=cfg.encoder_path).eval().requires_grad_(False)
        bank = build_demo_bank(cfg, reward_encoder)
        extra["reward_encoder"] = reward_encoder
    extra |= build_method(cfg, bank)
    if cfg.method == "acgd":
        wrappers = (*wrappers, StartStateWrapper)
    trainer = PolicyTrainer(
        cfg,
        policy,
        MultimodalReward(bank, cfg.reward),
        lambda: make_vector_env(cfg.env, cfg.max_steps, wrappers=wrappers),
        **extra,
    )
    result = trainer.run()
    logger.info("%s", json.dumps({k: v for k, v in result.items() if k != "history"}))
    return result


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(PolicyTrainConfig, train, argv)


if __name__ == "__main__":
    raise SystemExit(main())
