"""Evaluate a saved UCMR policy on seeded episodes, beside a random policy and the scripted demonstrator.

    ucmr-eval-policy --policy.path outputs/policy_cpu/seed0/checkpoint/policy --n_episodes 100
    ucmr-eval-policy --policy.path ... --env.cup blue_tall --out results/eval_blue_tall

Episodes use seeds `seed_start, seed_start + 1, ...` from the `split`'s range (docs/protocol.md):
`report` (default: a result's final policy), `selection` (a choice) or `monitor`; the seeds must lie
in that range, and the report names it. `lerobot_eval_command` plays the same seeds. The robot
performer and the macro-action env. Rows: the policy (most likely action), a uniformly random policy
(the floor) and the scripted robot demonstrator (the ceiling). Writes `<out>.json` and `<out>.md`.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import json
import logging
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ucmr_policy.constants import CUP_NAMES, ENV_TASKS, EPISODE_MACRO_STEPS, EVAL_SPLITS, REPORT_SEEDS
from ucmr_policy.rl.evaluate import evaluate, greedy_actions, random_actions, summarise
from ucmr_policy.rl.train import PolicyEnvConfig

logger = logging.getLogger("ucmr-eval-policy")
ROWS = ("policy", "random", "scripted")


@dataclass
class PolicyPath:
    path: str | None = None  # a LeRobot pretrained-policy folder (config.json + model.safetensors)


@dataclass
class EvalPolicyConfig:
    policy: PolicyPath = field(default_factory=PolicyPath)
    env: PolicyEnvConfig = field(default_factory=PolicyEnvConfig)
    n_episodes: int = 100
    split: str = "report"  # which seed range the episodes come from (docs/protocol.md)
    seed_start: int | None = None  # default: the split's first seed
    rows: list[str] = field(default_factory=lambda: list(ROWS))
    out: str = "outputs/eval/policy"

    def __post_init__(self) -> None:
        problems = []
        if self.n_episodes < 1:
            problems.append(f"n_episodes must be >= 1, got {self.n_episodes}")
        if self.split not in EVAL_SPLITS:
            problems.append(f"split must be one of {list(EVAL_SPLITS)}, got {self.split!r}")
        else:
            seeds = EVAL_SPLITS[self.split]
            if self.seed_start is None:
                self.seed_start = seeds.start
            if not seeds.holds(self.seed_start, max(self.n_episodes, 1)):
                problems.append(f"seeds {self.seed_start}+{self.n_episodes} are not all {seeds!r} seeds")
        bad = [r for r in self.rows if r not in ROWS]
        if bad:
            problems.append(f"rows must be a subset of {ROWS}, got {bad}")
        if self.env.cup not in CUP_NAMES:
            problems.append(f"env.cup must be one of {CUP_NAMES}, got {self.env.cup!r}")
        if "policy" in self.rows and not self.policy.path:
            problems.append("--policy.path is required for the policy row")
        if problems:
            raise ValueError("; ".join(problems))


def scripted_episodes(cfg: EvalPolicyConfig, seeds: list[int]) -> list[dict]:
    """The scripted robot demonstrator, tick by tick in continuous mode (it needs the env's state)."""
    from ucmr_policy.envs.demonstrator import ScriptedPourer
    from ucmr_policy.envs.pouring_env import PouringEnv

    env = PouringEnv(task=cfg.env.task, **cfg.env.env_kwargs(), action_mode="continuous", observe_pixels=False)
    out = []
    for seed in seeds:
        env.reset(seed=seed, options={"performer": "robot"})
        driver = ScriptedPourer(env, np.random.default_rng(seed), "success")
        while True:
            _, _, term, trunc, info = env.step(driver.act())
            if term or trunc or driver.done:
                break
        out.append(
            {
                "seed": seed,
                "success": bool(info["is_success"]),
                "in_target_ml": float(info["in_target_ml"]),
                "spilled_ml": float(info["spilled_ml"]),
            }
        )
    env.close()
    return out


def run(cfg: EvalPolicyConfig, command: str | None = None) -> dict:
    """Evaluate the configured rows; `command` is what the report says produced it (default: this CLI)."""
    from recipes.train_policy import make_vector_env

    seeds = list(range(cfg.seed_start, cfg.seed_start + cfg.n_episodes))
    results: dict[str, dict] = {}
    envs = None
    try:
        if "policy" in cfg.rows or "random" in cfg.rows:
            envs = make_vector_env(cfg.env)
        if "policy" in cfg.rows:
            policy = load_policy(cfg.policy.path)
            greedy = greedy_actions(policy, envs, EPISODE_MACRO_STEPS)
            results["policy"] = _row(evaluate(envs, greedy, seeds, EPISODE_MACRO_STEPS))
        if "random" in cfg.rows:
            results["random"] = _row(evaluate(envs, random_actions(envs, cfg.seed_start), seeds, EPISODE_MACRO_STEPS))
    finally:
        if envs is not None:
            envs.close()
    if "scripted" in cfg.rows:
        results["scripted"] = _row(scripted_episodes(cfg, seeds))
    report = {
        "command": command or "ucmr-eval-policy " + shlex.join(sys.argv[1:]),
        "policy_path": cfg.policy.path,
        "task": cfg.env.task,
        "cup": cfg.env.cup,
        "seeds": [seeds[0], seeds[-1]],
        "split": cfg.split,
        "rows": results,
    }
    write_report(report, Path(cfg.out))
    return report


def lerobot_eval_command(
    policy_path, env: PolicyEnvConfig, n_episodes: int, out, seed: int = REPORT_SEEDS.start
) -> list[str]:
    """The `lerobot-eval` command line that plays the same episodes as `ucmr-eval-policy` with `env`."""
    task = next(name for name, t in ENV_TASKS.items() if t == env.task)
    return [
        str(Path(sys.executable).parent / "lerobot-eval"),
        f"--policy.path={policy_path}",
        "--env.type=ucmr",
        f"--env.task={task}",
        f"--env.cup={env.cup}",
        f"--env.image_size={env.image_size}",
        f"--env.sample_rate={env.sample_rate}",
        f"--eval.n_episodes={n_episodes}",
        f"--eval.batch_size={min(env.num_envs, n_episodes)}",
        f"--seed={seed}",
        "--policy.device=cpu",
        f"--output_dir={out}",
        *([] if env.target_fraction is None else [f"--env.target_fraction={env.target_fraction}"]),
    ]


def lerobot_eval_successes(out) -> list[bool]:
    """Per-episode success from the `eval_info.json` that lerobot-eval wrote into `out`."""
    info = json.loads((Path(out) / "eval_info.json").read_text())
    return [bool(x) for x in info["per_task"][0]["metrics"]["successes"]]


def load_policy(path: str):
    from ucmr_policy.policies.ucmr import UCMRPolicy

    if not (Path(path) / "config.json").exists():
        raise cli.ConfigError(f"policy.path {path} is not a saved policy folder (no config.json)")
    policy = UCMRPolicy.from_pretrained(path)
    policy.eval()
    return policy


def _row(episodes: list[dict]) -> dict:
    return {**summarise(episodes), "per_episode": episodes}


def write_report(report: dict, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(report, indent=1))
    lines = [
        f"# Policy evaluation: {report['task']}, cup {report['cup']}, seeds {report['seeds'][0]}-{report['seeds'][1]}",
        "",
        f"`{report['command']}`",
        "",
        "| row | episodes | success rate | in target (ml) | spilled (ml) |",
        "|---|--:|--:|--:|--:|",
    ]
    for name, row in report["rows"].items():
        lines.append(
            f"| {name} | {row['episodes']} | {100 * row['success_rate']:.1f} % | {row['in_target_ml']:.1f} | "
            f"{row['spilled_ml']:.1f} |"
        )
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(EvalPolicyConfig, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
