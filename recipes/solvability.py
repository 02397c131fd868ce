"""Can the discrete action set solve each task at all? A beam search over macro actions, with the truth.

    ucmr-solvability                      # -> results/solvability_cpu.{json,md}
    ucmr-solvability --tasks='[quantitative]' --target_fraction=0.1 \
        --out=results/solvability_cpu_quantitative_10    # one quantitative target (default: the task's 50 %)

Why: a policy table where every method scores 0 % says nothing about the methods if no sequence of the
env's 10 macro actions succeeds from the episode's start. This searches for one with the simulator's
snapshot / restore and its truth (volumes, `is_success`): an analysis of the env, not a policy, reward or
labeler, so reading the truth is allowed here and nowhere in training.

Protocol. From `reset(seed)` of the discrete-mode env (default cup, the CPU image size, pixels off), a
beam of `width` action sequences is grown one macro step at a time: each sequence is extended by every
action, candidates that reach the same (pose, volumes) state are merged, and the best `width` by
`score` go on (score: ml in the cup, or minus the distance to the target for the quantitative task,
minus `spill_penalty` x ml spilled). The report gives, per task and reset seed, the best successful
sequence found, and the most ml ever in the cup while no more than the spill tolerance was on the
table. A beam keeps the best-filled states and can prune a slow, clean pour, so where it finds no
success the 66 open-loop sequences of `recipes.reward_landscape`'s grammar (k tilts, h holds, untilts)
are played too. Either finds what exists only within its reach: "none found" is evidence, not proof.
"""

from __future__ import annotations

from data_tools import cli
from data_tools.cli import run_cli

# isort: split

import sys
import time
from dataclasses import dataclass, field


@dataclass
class SolvabilityConfig:
    tasks: list[str] = field(default_factory=lambda: ["water", "quantitative", "sand"])
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2, 3])
    width: int = 48
    target_fraction: float | None = None  # quantitative only: the cup fraction to pour (None: the task's)
    spill_penalty: float = 4.0
    image_size: int = 64  # the CPU scale's; pixels are off, it only sizes the scene
    out: str = "results/solvability_cpu"

    def __post_init__(self) -> None:
        from ucmr_policy.constants import TASK_NAMES

        problems = []
        if unknown := [t for t in self.tasks if t not in TASK_NAMES]:
            problems.append(f"unknown task(s) {unknown}; tasks: {list(TASK_NAMES)}")
        if self.width < 1 or not self.seeds or not self.tasks:
            problems.append("width must be >= 1 and tasks, seeds non-empty")
        if self.target_fraction is not None and self.tasks != ["quantitative"]:
            problems.append(f"target_fraction is for the quantitative task alone; tasks must be ['quantitative'], "
                            f"got {self.tasks}")  # fmt: skip
        if self.target_fraction is not None and not 0 < self.target_fraction <= 1:
            problems.append(f"target_fraction must be in (0, 1], got {self.target_fraction}")
        if self.spill_penalty < 0:
            problems.append(f"spill_penalty must be >= 0, got {self.spill_penalty}")
        if problems:
            raise ValueError("; ".join(problems))


def score(env, in_cup: float, spilled: float, penalty: float) -> float:
    fill = -abs(in_cup - env.target_ml) if env.task.quantitative else in_cup
    return fill - penalty * spilled


def beam_search(env, seed: int, width: int, spill_penalty: float) -> dict:
    """The best successful macro-action sequence found from `env.reset(seed=seed)` (see the protocol)."""
    import numpy as np

    env.reset(seed=seed)
    beams = [((), env.snapshot())]
    success, clean = None, {"in_target_ml": 0.0, "actions": []}
    tolerance = env.task.spill_tolerance_ml
    while beams:  # a sequence that ends (truncation after the last macro step) is not extended
        candidates: dict[tuple, tuple] = {}
        for actions, snapshot in beams:
            for action in range(env.action_space.n):
                env.restore(snapshot)
                _, _, terminated, truncated, info = env.step(action)
                in_cup, spilled = info["in_target_ml"], info["spilled_ml"]
                value = score(env, in_cup, spilled, spill_penalty)
                seq = [*actions, action]
                if info["is_success"] and (success is None or value > success["score"]):
                    success = {"actions": seq, "in_target_ml": in_cup, "spilled_ml": spilled, "score": value}
                if spilled <= tolerance and in_cup > clean["in_target_ml"]:
                    clean = {"in_target_ml": in_cup, "actions": seq}
                if terminated or truncated:
                    continue
                key = (*np.round(env.tool_pos, 4), round(float(env.tool_tilt), 4), round(in_cup, 2), round(spilled, 2))
                if key not in candidates or candidates[key][2] < value:
                    candidates[key] = (tuple(seq), env.snapshot(), value)
        ranked = sorted(candidates.values(), key=lambda c: -c[2])[:width]
        beams = [(actions, snapshot) for actions, snapshot, _ in ranked]
    return {"seed": seed, "success": success, "most_in_cup_within_spill_tolerance": clean}


def grammar_wins(env, seed: int, spill_penalty: float) -> list[dict]:
    """Every sequence of `recipes.reward_landscape`'s grammar (k tilts, h holds, untilts) that succeeds
    from `env.reset(seed=seed)`: the open-loop pours a beam that keeps the best-filled states can prune."""
    from recipes.reward_landscape import grammar

    wins = []
    for sequence in grammar():
        env.reset(seed=seed)
        for action in sequence:
            _, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        if info["is_success"]:
            value = score(env, info["in_target_ml"], info["spilled_ml"], spill_penalty)
            wins.append({"actions": sequence, "in_target_ml": info["in_target_ml"], "spilled_ml": info["spilled_ml"],
                         "score": value})  # fmt: skip
    return wins


def search(env, seed: int, width: int, spill_penalty: float) -> dict:
    """The beam search, and the grammar where the beam found no success."""
    found = beam_search(env, seed, width, spill_penalty)
    found["found_by"] = "beam" if found["success"] else None
    if found["success"] is None and (wins := grammar_wins(env, seed, spill_penalty)):
        found["success"], found["found_by"] = max(wins, key=lambda w: w["score"]), "grammar"
    return found


def run(cfg: SolvabilityConfig, argv: list[str]) -> dict:
    from ucmr_policy.constants import MACRO_ACTIONS
    from ucmr_policy.envs.pouring_env import PouringEnv

    tasks = {}
    for task in cfg.tasks:
        env = PouringEnv(task=task, render_mode=None, observe_pixels=False, image_size=cfg.image_size,
                         target_fraction=cfg.target_fraction)  # fmt: skip
        start = time.perf_counter()
        searches = [search(env, s, cfg.width, cfg.spill_penalty) for s in cfg.seeds]
        tasks[task] = {"target_ml": env.target_ml, "spill_tolerance_ml": env.task.spill_tolerance_ml,
                       "start_tilt_deg": env.config.macro_start(env.material)[1],
                       "searches": searches, "wall_s": round(time.perf_counter() - start, 1)}  # fmt: skip
        env.close()
    command = cli.command_line("ucmr-solvability", argv)
    report = {"command": command, "actions": list(MACRO_ACTIONS), "width": cfg.width,
              "spill_penalty": cfg.spill_penalty, "tasks": tasks}  # fmt: skip
    report = cli.write_result(report, cfg.out, markdown)
    print(markdown(report))
    return report


def markdown(report: dict) -> str:
    from ucmr_policy.constants import EPISODE_MACRO_STEPS

    names = report["actions"]
    lines = [
        "# Can the discrete actions solve each task? (beam search with the simulator's truth)",
        "",
        f"Beam width {report['width']}, spill penalty {report['spill_penalty']} per ml; per reset seed: the best "
        f"successful sequence of {EPISODE_MACRO_STEPS} macro actions found, and the most ml in the cup with no more "
        "than the spill tolerance on the table; start tilt: the container's at reset. An analysis of the env (it "
        "reads the truth); no policy or reward does.",
        "",
        "| task | start tilt | target ml | seed | success found | its ml in cup / spilled | actions "
        "| most in cup, spill within tolerance (beam) |",
        "|---|--:|--:|--:|---|---|---|--:|",
    ]  # fmt: skip
    for name, task in report["tasks"].items():
        for s in task["searches"]:
            hit = s["success"]
            volumes = f"{hit['in_target_ml']:.1f} / {hit['spilled_ml']:.1f}" if hit else "-"
            actions = " ".join(names[a] for a in hit["actions"]) if hit else "-"
            clean = s["most_in_cup_within_spill_tolerance"]["in_target_ml"]
            tilt, found = f"{task['start_tilt_deg']:.0f}°", f"yes ({s['found_by']})" if hit else "no"
            lines.append(f"| {name} | {tilt} | {task['target_ml']:.0f} | {s['seed']} | {found} | "
                         f"{volumes} | {actions} | {clean:.1f} |")  # fmt: skip
    lines += ["", f"From: `{report['command']}`"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    return run_cli(SolvabilityConfig, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
