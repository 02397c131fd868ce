"""Policy training speed: env steps per second of the whole learning loop against bare env stepping.

The learning loop is `PolicyTrainer.iterate` at CPU scale (8 sync envs, 64 px frames, 48 kHz audio,
the CPU-scale UCMR encoder architecture, the multimodal reward against 10 demos, PPO update, Self-BC
pool): env + encoder forward + formants + reward + update. The floor is the same vector env stepping
uniformly random macro actions for the same number of whole episodes from the same seeds: the
simulator work any learner must pay. The two are timed in interleaved blocks and the medians are
compared, so a noisy machine affects both alike. The encoder is random-init and the demos are
random arrays: neither changes the cost.

    python benchmarks/policy_speed.py [--blocks 5] [--num_envs 8] [--audio_term listening]

`--audio_term listening` runs the loop with the listening reward (`ucmr_policy.rewards.listening`: the
listener and fill tracker over every env's step audio, in the reward thread) instead of Eq. 4's
formant cosine; the demos' resonance is random within the cup's range (it does not change the cost).

Prints a header (command, date, commit, load), one line per block, then one JSON object on the last line
(target: overhead_ratio <= 1.5). Committed runs: `benchmarks/results/policy_speed.txt` (formants) and
`benchmarks/results/policy_speed_listening.txt`.
"""

from __future__ import annotations

import data_tools.cli  # noqa: F401  (first: sets the OpenMP wait policy before torch loads)

# isort: split

import argparse
import json
import platform
import subprocess
import sys
import time

import numpy as np
import torch
from bench_common import header  # benchmarks/ is the script's folder

from ucmr_policy.audio.formants import FORMANT_FEATURE_NAMES
from ucmr_policy.physics import air_column_resonances
from ucmr_policy.rewards.listening import CupGeometry
from ucmr_policy.rewards.multimodal import DemoBank, MultimodalReward
from ucmr_policy.rl.evaluate import evaluate, random_actions
from ucmr_policy.rl.train import PolicyTrainConfig, PolicyTrainer


def build(num_envs: int, tmp: str, audio_term: str = "formants"):
    from recipes.train_policy import make_vector_env
    from ucmr_policy.policies.ucmr import UCMRConfig, UCMRPolicy

    cfg = PolicyTrainConfig(
        encoder_path="unused", episodes=10 * num_envs * 2, rounds_per_iteration=2, output_dir=tmp, progress=False
    )
    cfg.env.num_envs, cfg.env.image_size = num_envs, 64
    cfg.eval.episodes = 0
    cfg.reward.audio_term = audio_term
    config = UCMRConfig(
        encoder_backbone="resnet_small", encoder_image_size=64, encoder_proj_dim=512, encoder_pred_dim=128, device="cpu"
    )
    config.default_features((3, 64, 64))
    policy = UCMRPolicy(config).eval()
    rng = np.random.default_rng(0)
    cup = CupGeometry.of(cfg.env.cup)
    empty, full = (air_column_resonances(column, cup.radius_m, 1)[0] for column in (cup.height_m, 0.02))
    bank = DemoBank(
        [rng.normal(size=(180, 512)).astype(np.float32) for _ in range(10)],
        [rng.normal(size=(180, len(FORMANT_FEATURE_NAMES))).astype(np.float32) for _ in range(10)],
        resonance_hz=[np.sort(rng.uniform(empty, full, 180)).astype(np.float32) for _ in range(10)],
        cups=[cup] * 10,
    )
    trainer = PolicyTrainer(cfg, policy, MultimodalReward(bank, cfg.reward), lambda: None)
    return cfg, trainer, make_vector_env(cfg.env, cfg.max_steps)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--blocks", type=int, default=5)
    parser.add_argument("--num_envs", type=int, default=8)
    parser.add_argument("--audio_term", choices=("formants", "listening"), default="formants")
    args = parser.parse_args()
    print(header("policy_speed.py", sys.argv[1:]), flush=True)
    torch.set_num_threads(1)
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cfg, trainer, envs = build(args.num_envs, tmp, args.audio_term)
        loop_steps, floor_steps = [], []
        trainer.iterate(envs)  # warm-up: GL contexts, allocator, first formant plans
        loop, floor = [], []
        for block in range(args.blocks):
            t0 = time.perf_counter()
            stats = trainer.iterate(envs)
            loop.append(time.perf_counter() - t0)
            loop_steps.append(stats["env_steps"])
            seeds = list(range(block * 1000, block * 1000 + cfg.episodes_per_iteration))
            t0 = time.perf_counter()
            episodes = evaluate(envs, random_actions(envs, block), seeds, cfg.max_steps)
            floor.append(time.perf_counter() - t0)
            steps = sum(e["steps"] for e in episodes)
            floor_steps.append(steps)
            print(
                f"block {block}: loop {loop[-1]:.2f} s ({loop_steps[-1]} steps), "
                f"floor {floor[-1]:.2f} s ({steps} steps)"
            )
        envs.close()
    # Per env step: episodes that end early (a collision, an empty source) make blocks differ in length.
    loop_s = float(np.median(np.array(loop) / np.array(loop_steps)))
    floor_s = float(np.median(np.array(floor) / np.array(floor_steps)))
    result = {
        "loop_env_steps_per_s": round(1 / loop_s, 2),
        "bare_env_steps_per_s": round(1 / floor_s, 2),
        "overhead_ratio": round(loop_s / floor_s, 3),
        "loop_block_s": [round(x, 3) for x in loop],
        "floor_block_s": [round(x, 3) for x in floor],
        "loop_block_steps": loop_steps,
        "floor_block_steps": floor_steps,
        "num_envs": args.num_envs,
        "audio_term": args.audio_term,
        "targets": {"overhead_ratio": "<= 1.5"},
        "commit": subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
        ).stdout.strip(),
        "machine": f"{platform.machine()}, torch threads 1, MUJOCO_GL=egl",
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
