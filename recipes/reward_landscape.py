"""How hard the macro-action task is, and how the multimodal reward ranks successes and failures.

    python -m recipes.reward_landscape --encoder_path outputs/encoder_cpu_x24/encoder \
        --dataset_root outputs/datasets/cpu_x24/water --out results/reward_landscape_cpu_water

Plays fixed macro-action sequences (a small grammar: k tilts then untilts or holds) and biased random
sequences (tilt more likely) on seeds from 1000, the same start states as the test split, and records
for each episode its success (simulator truth, for this analysis only) and its summed reward. Writes
`<out>.json` and `<out>.md`: success counts, and the mean reward of successful vs failed episodes.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import json
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ucmr_policy.constants import EPISODE_MACRO_STEPS, MACRO_ACTIONS

TILT, UNTILT, UP, DOWN = (MACRO_ACTIONS.index(a) for a in ("+tilt", "-tilt", "+z", "-z"))


@dataclass
class RewardLandscapeConfig:
    encoder_path: str | None = None
    dataset_root: str | None = None
    train_config: str = "recipes/configs/policy_cpu.yaml"
    random_episodes: int = 240
    seeds_per_sequence: int = 8
    seed: int = 0
    out: str = "results/reward_landscape_cpu_water"

    def __post_init__(self) -> None:
        if not self.encoder_path or not self.dataset_root:
            raise ValueError("--encoder_path and --dataset_root are required")


def grammar() -> list[list[int]]:
    """k tilts (15 deg each), then untilt or hold (+z/-z) for the rest of the 10 steps."""
    out = []
    for k in range(3, 8):
        rest = EPISODE_MACRO_STEPS - k
        out.append([TILT] * k + [UNTILT] * rest)
        out.append([TILT] * k + [UP, DOWN] * (rest // 2) + [UNTILT] * (rest % 2))
    return out


def play(envs, policy, reward, sample_rate: int, sequences: list[list[int]], seeds: list[int]) -> list[dict]:
    from ucmr_policy.rewards.multimodal import step_formants
    from ucmr_policy.rl.rollout import final_view

    n, out = envs.num_envs, []
    for start in range(0, len(sequences), n):
        seqs, sds = sequences[start : start + n], seeds[start : start + n]
        pad = n - len(seqs)
        seqs, sds = seqs + [seqs[-1]] * pad, sds + [sds[-1]] * pad
        obs, _ = envs.reset(seed=sds)
        total, alive, fin = np.zeros(n), np.ones(n, bool), [None] * n
        for t in range(EPISODE_MACRO_STEPS):
            obs, _, term, trunc, info = envs.step(np.array([s[t] for s in seqs]))
            done = np.asarray(term) | np.asarray(trunc)
            images, audio = final_view(obs, info, done)
            r, _ = reward(policy.features(images), step_formants(audio, sample_rate), np.full(n, t + 1))
            total += r.numpy() * alive
            for i in np.flatnonzero(done & alive):
                fi = info["final_info"]
                fin[i] = (bool(fi["is_success"][i]), float(fi["in_target_ml"][i]), float(fi["spilled_ml"][i]))
            alive &= ~done
            if not alive.any():
                break
        for i in range(n - pad):
            out.append({"sequence": seqs[i], "seed": sds[i], "reward": float(total[i]), "success": fin[i][0],
                        "in_target_ml": fin[i][1], "spilled_ml": fin[i][2]})  # fmt: skip
    return out


def run(cfg: RewardLandscapeConfig, argv: list[str] | None = None) -> dict:
    from recipes.train_policy import build_policy, build_reward, make_vector_env
    from ucmr_policy.rl.train import PolicyTrainConfig

    torch.set_num_threads(1)
    tcfg = cli.parse_config(
        PolicyTrainConfig,
        [
            f"--config_path={cfg.train_config}",
            f"--encoder_path={cfg.encoder_path}",
            f"--dataset.root={cfg.dataset_root}",
        ],
    )
    policy = build_policy(cfg.encoder_path)
    reward = build_reward(tcfg, policy)
    envs = make_vector_env(tcfg.env, tcfg.max_steps)
    rng = np.random.default_rng(cfg.seed)
    probs = np.full(len(MACRO_ACTIONS), 0.1)
    probs[TILT], probs[UNTILT] = 0.35, 0.2
    probs /= probs.sum()
    fixed = [s for s in grammar() for _ in range(cfg.seeds_per_sequence)]
    fixed_seeds = [1000 + i % cfg.seeds_per_sequence for i in range(len(fixed))]
    rand = [
        rng.choice(len(MACRO_ACTIONS), size=EPISODE_MACRO_STEPS, p=probs).tolist() for _ in range(cfg.random_episodes)
    ]
    try:
        episodes = {
            "fixed": play(envs, policy, reward, tcfg.env.sample_rate, fixed, fixed_seeds),
            "random": play(envs, policy, reward, tcfg.env.sample_rate, rand, [1000 + i for i in range(len(rand))]),
        }
    finally:
        envs.close()
    everything = episodes["fixed"] + episodes["random"]
    ranked = sorted(everything, key=lambda e: -e["reward"])
    summary = {
        "command": "python -m recipes.reward_landscape " + shlex.join(argv if argv is not None else sys.argv[1:]),
        "random_success": f"{sum(e['success'] for e in episodes['random'])}/{len(episodes['random'])}",
        "fixed_success_by_sequence": {
            str(s): f"{sum(e['success'] for e in episodes['fixed'] if e['sequence'] == s)}/{cfg.seeds_per_sequence}"
            for s in grammar()
        },
        "mean_reward_success": _mean([e["reward"] for e in everything if e["success"]]),
        "mean_reward_failure": _mean([e["reward"] for e in everything if not e["success"]]),
        "successes_among_top_10_rewarded": sum(e["success"] for e in ranked[:10]),
        "episodes": episodes,
    }
    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    lines = [
        "# Reward landscape of the macro-action task (PourWater-v0, default cup)", "", f"`{summary['command']}`", "",
        f"Biased random sequences: {summary['random_success']} successful.", "",
        "| fixed sequence (0..5 = " + " ".join(MACRO_ACTIONS) + ") | successes |", "|---|--:|",
        *[f"| {s} | {v} |" for s, v in summary["fixed_success_by_sequence"].items()], "",
        f"Mean summed reward: successful episodes {summary['mean_reward_success']}, failed "
        f"{summary['mean_reward_failure']}; successes among the 10 best-rewarded episodes: "
        f"{summary['successes_among_top_10_rewarded']}.",
    ]  # fmt: skip
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    return summary


def _mean(values: list[float]) -> float | None:
    return round(float(np.mean(values)), 3) if values else None


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(RewardLandscapeConfig, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
