"""Labeler accuracy per task against the simulator's ground truth -> results/labeler_accuracy.json.

    python -m data_tools.labeler_accuracy --config_path recipes/configs/data_cpu.yaml

Collects the preset's datasets (or continues / reuses them: collection is resumable and a finished
dataset is not collected again), refits the unsupervised labeler on each, and reports how often its
labels agree with `gt_audio_label`, overall and per kind of episode, with per-class recall and the
confusion matrix. The issue's target is >= 95 % per task.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from data_tools.collect import CollectConfig, collect_task
from data_tools.schema import SchemaError


@dataclass
class AccuracyConfig(CollectConfig):
    out: str = "results/labeler_accuracy.json"
    target: float = 0.95


def run(cfg: AccuracyConfig) -> dict:
    if not cfg.finalize:
        raise SchemaError("labeler accuracy needs finalize=true")
    results = {}
    for task in cfg.tasks:
        report = collect_task(cfg, task)
        fin = report["finalize"]
        results[task] = {
            "accuracy": fin["labeler_accuracy"],
            "frames": fin["frames"],
            "episodes": fin["episodes"],
            "label_counts": fin["label_counts"],
            "by_kind": fin["accuracy"],
            "root": report["root"],
        }
    collect_cfg = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("out", "target")}
    out = {
        "target": cfg.target,
        "passed": all(r["accuracy"] >= cfg.target for r in results.values()),
        "accuracy": {t: r["accuracy"] for t, r in results.items()},
        "tasks": results,
        "collect_config": collect_cfg,
    }
    path = Path(cfg.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    return out


def main(argv: list[str] | None = None) -> int:
    from data_tools.cli import run_cli

    def body(cfg: AccuracyConfig) -> None:
        out = run(cfg)
        print(json.dumps({"accuracy": out["accuracy"], "target": out["target"], "passed": out["passed"],
                          "out": cfg.out}))  # fmt: skip

    return run_cli(AccuracyConfig, body, argv)


if __name__ == "__main__":
    raise SystemExit(main())
