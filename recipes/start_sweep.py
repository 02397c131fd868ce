"""Where a discrete-mode pour of a material should start: the tilt / hold grammar's successes per offset.

    ucmr-start-sweep                      # -> results/start_sweep_cpu.{json,md}

Why: water's discrete start (12 cm before and 10 cm above the cup's rim, tilted 40 deg) was set by
playing fixed sequences with the simulator's truth (docs/policy.md). Sand pours 33 deg further over and
its stream leaves the lip slowly, so from water's pose every sand stream landed short of the cup. This
measures, for the swept task, every start offset of a grid the same way, and the reference task at its
configured start, so the granular offset of `PouringConfig` is chosen by a committed command.

Protocol. For each offset (x, z from the cup's rim centre; y = 0) the grammar of
`recipes.reward_landscape` (k tilts, h holds, then untilts, 66 sequences) is played from `reset(seed)`
of the discrete-mode env (default cup, pixels off) on the validation seeds (from 500,000; the policy
tables' test seeds are never used), at the material's start tilt (`PouringConfig.macro_start`), and its
successes counted with the simulator's truth: an analysis of the env, like `recipes.solvability`; no
policy, reward or labeler reads the truth. The best offset is the one with the most successes (ties:
the nearest to the reference task's offset).
"""

from __future__ import annotations

from data_tools import cli
from data_tools.cli import run_cli

# isort: split

import dataclasses
import sys
import time
from dataclasses import dataclass, field


@dataclass
class StartSweepConfig:
    task: str = "sand"
    reference_task: str = "water"
    x_offsets_m: list[float] = field(default_factory=lambda: [-0.12, -0.09, -0.075, -0.06, -0.045, -0.03, 0.0])
    z_offsets_m: list[float] = field(default_factory=lambda: [0.05, 0.10, 0.15])
    seeds: int = 6
    image_size: int = 64  # the CPU scale's; pixels are off, it only sizes the scene
    out: str = "results/start_sweep_cpu"

    def __post_init__(self) -> None:
        from ucmr_policy.constants import TASK_NAMES

        problems = []
        if unknown := [t for t in (self.task, self.reference_task) if t not in TASK_NAMES]:
            problems.append(f"unknown task(s) {unknown}; tasks: {list(TASK_NAMES)}")
        if not self.x_offsets_m or not self.z_offsets_m:
            problems.append("x_offsets_m and z_offsets_m must be non-empty")
        if self.seeds < 1:
            problems.append(f"seeds must be >= 1, got {self.seeds}")
        if problems:
            raise ValueError("; ".join(problems))


def grammar_successes(env, offset: tuple[float, float, float], seeds: list[int]) -> dict:
    """Successes of the grammar's sequences from `offset` (start tilt as configured) on `seeds`."""
    from recipes.reward_landscape import grammar
    from recipes.solvability import grammar_wins

    env.config = dataclasses.replace(env.config, start_offset=offset, granular_macro_start_offset=offset)
    wins = [{"sequence": w["actions"], "seed": seed, "in_target_ml": w["in_target_ml"]}
            for seed in seeds for w in grammar_wins(env, seed, 0.0)]  # fmt: skip
    return {"offset_m": list(offset), "successes": len(wins), "episodes": len(grammar()) * len(seeds), "won": wins}


def best_offset(sweep: list[dict], reference: list[float]) -> list[float]:
    """The offset with the most successes; ties go to the one nearest the reference task's."""
    import numpy as np

    def distance(row: dict) -> float:
        return float(np.linalg.norm(np.subtract(row["offset_m"], reference)))

    return min(sweep, key=lambda row: (-row["successes"], distance(row)))["offset_m"]


def run(cfg: StartSweepConfig, argv: list[str]) -> dict:
    from recipes.reward_landscape import VALIDATION_SEED_START
    from ucmr_policy.envs.pouring_env import PouringEnv

    seeds = [VALIDATION_SEED_START + i for i in range(cfg.seeds)]
    start = time.perf_counter()
    ref_env = PouringEnv(task=cfg.reference_task, render_mode=None, observe_pixels=False, image_size=cfg.image_size)
    ref_offset, ref_tilt = ref_env.config.macro_start(ref_env.material)
    reference = grammar_successes(ref_env, tuple(ref_offset), seeds)
    ref_env.close()
    env = PouringEnv(task=cfg.task, render_mode=None, observe_pixels=False, image_size=cfg.image_size)
    configured, tilt = env.config.macro_start(env.material)
    sweep = [grammar_successes(env, (x, 0.0, z), seeds) for z in cfg.z_offsets_m for x in cfg.x_offsets_m]
    env.close()
    report = {
        "command": cli.command_line("ucmr-start-sweep", argv),
        "seeds": seeds,
        "reference": {"task": cfg.reference_task, "start_tilt_deg": ref_tilt, **reference},
        "task": cfg.task,
        "start_tilt_deg": tilt,
        "configured_offset_m": list(configured),
        "best_offset_m": best_offset(sweep, list(ref_offset)),
        "sweep": sweep,
        "wall_s": round(time.perf_counter() - start, 1),
    }
    report = cli.write_result(report, cfg.out, markdown)
    print(markdown(report))
    return report


def markdown(report: dict) -> str:
    ref = report["reference"]
    xs = sorted({row["offset_m"][0] for row in report["sweep"]})
    zs = sorted({row["offset_m"][2] for row in report["sweep"]})
    cell = {(row["offset_m"][0], row["offset_m"][2]): row for row in report["sweep"]}
    episodes = report["sweep"][0]["episodes"]
    lines = [
        f"# Where a discrete-mode {report['task']} pour starts: the tilt / hold grammar's successes per offset",
        "",
        f"Successes of the {episodes // len(report['seeds'])} grammar sequences (k tilts, h holds, untilts) on "
        f"validation seeds "
        f"{report['seeds'][0]}-{report['seeds'][-1]} ({episodes} episodes per offset), from the container "
        f"offset (x before, z above the cup's rim centre), tilted {report['start_tilt_deg']:.0f}°; the simulator's "
        f"truth judges (an analysis of the env; no policy or reward reads it). Reference: {ref['task']} from its "
        f"start {_cm(ref['offset_m'])} at {ref['start_tilt_deg']:.0f}°: {ref['successes']} of {ref['episodes']}.",
        "",
        "| z above rim \\ x from rim | " + " | ".join(f"{x * 100:+.1f} cm" for x in xs) + " |",
        "|---|" + "--:|" * len(xs),
    ]
    for z in zs:
        marks = []
        for x in xs:
            row = cell.get((x, z))
            mark = "" if row is None else str(row["successes"])
            if row is not None and row["offset_m"] == report["configured_offset_m"]:
                mark = f"**{mark}** (configured)"
            marks.append(mark)
        lines.append(f"| {z * 100:.1f} cm | " + " | ".join(marks) + " |")
    agrees = report["best_offset_m"] == report["configured_offset_m"]
    lines += [
        "",
        f"Most successes: {_cm(report['best_offset_m'])}; the env's configured {report['task']} start is "
        f"{_cm(report['configured_offset_m'])}{' (the same)' if agrees else ' (NOT the best: update PouringConfig)'}.",
        f"Wall time {report['wall_s'] / 60:.0f} min. From: `{report['command']}`",
    ]
    return "\n".join(lines) + "\n"


def _cm(offset: list[float]) -> str:
    return f"({offset[0] * 100:+.1f}, {offset[1] * 100:+.1f}, {offset[2] * 100:+.1f}) cm"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    return run_cli(StartSweepConfig, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
