"""Every table of the two papers at one scale: a thin front over the DVC pipeline (`dvc.yaml`).

    ucmr-reproduce --scale cpu                      # = dvc repro of every cpu stage: runs what is stale
    ucmr-results-status                             # what is current, and why not (no outputs/ needed)
    ucmr-reproduce --scale cpu --part table2_acgd   # one part's runs (the command of its dvc stage)

DVC decides what is stale (content hashes of each stage's code, params and data in `dvc.lock`) and runs
the stages in order: datasets, encoders, the reward landscapes ACGD reads its threshold from, each part,
Table I, the EC² table, the rendered tables. A part is one `recipes.policy_results` experiment on the
dataset and encoder its upstream stages built under `outputs/reproduce/<scale>`; every training run
resumes after a kill, so rerunning the command (or `dvc repro`) goes on where it stopped. Each part's JSON
stores the resolved configs it ran with (data, encoder, every variant's training) and the commit.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import dataclasses
import json
import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from data_tools.schema import DataToolsError
from recipes import parts, policy_results
from recipes.parts import ENCODER_LABELS, OTHER_CUPS, PARTS, SCALES, TABLE2_PAPER, TASK, Part
from ucmr_policy.encoders.checkpoint import saved_weights_fingerprint


@dataclass
class ReproduceConfig:
    scale: str = "cpu"
    part: str | None = None  # run this part's experiment (its inputs must exist: `dvc repro` builds them)
    parallel: int = 2  # training runs side by side

    def __post_init__(self) -> None:
        problems = []
        if self.scale not in SCALES:
            problems.append(f"scale must be one of {SCALES}, got {self.scale!r}")
        if self.part is not None and self.part not in PARTS:
            problems.append(f"unknown part {self.part!r}; parts: {list(PARTS)}")
        if self.parallel < 1:
            problems.append(f"parallel must be >= 1, got {self.parallel}")
        if problems:
            raise ValueError("; ".join(problems))


def _resolved(config_class: type, argv: list[str], drop: tuple[str, ...]) -> dict:
    cfg = cli.parse_config(config_class, argv)
    resolved = json.loads(json.dumps(dataclasses.asdict(cfg), default=str))
    return {k: v for k, v in resolved.items() if k not in drop}


def data_config(scale: str, task: str = TASK) -> dict:
    from data_tools.collect import CollectConfig

    argv = [f"--config_path={parts.config('data', scale)}", f"--tasks=[{task}]"]
    return _resolved(CollectConfig, argv, drop=("root", "progress"))


def encoder_config(encoder: str, scale: str) -> dict:
    from recipes.train_encoder import TrainEncoderConfig

    kind = "encoder" if encoder == "ucmr" else "encoder_generic"
    argv = [f"--config_path={parts.config(kind, scale)}"]
    return _resolved(TrainEncoderConfig, argv, drop=("output_dir", "dataset", "progress", "resume", "num_threads"))


def results_config(cfg: ReproduceConfig, part: Part) -> policy_results.PolicyResultsConfig:
    scale = cfg.scale
    return policy_results.PolicyResultsConfig(
        train_config=parts.config("policy", scale),
        encoder_path=parts.encoder_dir(scale, part.encoder, part.task),
        dataset_root=parts.dataset_dir(scale, part.task),
        variants=list(part.variants),
        train_overrides=part.train_flags("results", scale),
        runs_dir=f"{parts.work(scale)}/{part.runs}",
        parallel=cfg.parallel,
        lerobot_eval_check=part.name == "table2_ours",
        generalization_cups=OTHER_CUPS if part.other_cups else [],
        out=str(part.out("results", scale)),
        title=f"{part.title}, task {part.task} ({scale} scale; encoder: {ENCODER_LABELS[part.encoder]})",
        paper_best=dict(part.paper_best) or dict(TABLE2_PAPER.get(part.row, {})),  # the paper has no simple-CNN row
    )


def run_part(cfg: ReproduceConfig, part: Part) -> dict:
    rc = results_config(cfg, part)
    missing = [p for p in (rc.dataset_root, rc.encoder_path) if not Path(p).exists()]
    if missing:
        raise DataToolsError(f"part {part.name} reads {missing}, which is missing: `dvc repro "
                                f"{cfg.scale}_part_{part.name}` builds its inputs first")  # fmt: skip
    argv = [f"--scale={cfg.scale}", f"--part={part.name}"]
    start = time.perf_counter()
    results = policy_results.collect(rc)
    extra = {
        "config": {"data": data_config(cfg.scale, part.task), "encoder": encoder_config(part.encoder, cfg.scale)},
        "encoder_path": rc.encoder_path,
        "encoder_fingerprint": saved_weights_fingerprint(rc.encoder_path),  # which build (tables list builds)
        "dataset_root": rc.dataset_root,
        "wall_s_this_call": round(time.perf_counter() - start, 1),
    }
    return policy_results.write(rc, results, argv, command="ucmr-reproduce " + shlex.join(argv), extra=extra)


def scale_targets(scale: str) -> list[str]:
    """The last stages of a scale: `dvc repro` of these runs every stage of that scale that is stale."""
    return [f"{scale}_tables", f"{scale}_table1", f"{scale}_ec2"]


def run(cfg: ReproduceConfig) -> None:
    if cfg.part is not None:
        run_part(cfg, PARTS[cfg.part])
    else:
        # the stages' commands are this environment's console scripts, wherever the shell's PATH points
        bin_dir = str(Path(sys.executable).parent)
        env = {**os.environ, "PATH": os.pathsep.join([bin_dir, os.environ.get("PATH", "")])}
        command = ["dvc", "repro", *scale_targets(cfg.scale)]
        print("running", shlex.join(command), flush=True)
        subprocess.run(command, check=True, env=env)


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(ReproduceConfig, run, argv if argv is not None else sys.argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
