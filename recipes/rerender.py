"""`ucmr-rerender`: every committed result table rendered again from its JSON. A table is a pure function of
its JSON, so this changes nothing unless a renderer did (then commit the tables it rewrote); tests check
that each committed table is its JSON rendered.

    ucmr-rerender                 # rewrite every table under results/
    ucmr-rerender --check true    # only say which differ (exit 2 if any)
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from data_tools.schema import DataToolsError
from recipes import (
    actor_probe,
    ec2_fewshot,
    fill_estimate,
    pilot_table,
    pipeline,
    policy_results,
    reward_landscape,
    scene_probe,
    solvability,
    start_sweep,
    table1,
    tables,
)

# The result families under results/ whose JSON renders to the .md beside it (glob patterns: `*` stays in one
# folder). Each part of the policy tables is a JSON that records `train_configs`, whatever its name.
FAMILIES = {
    "table1_*.json": table1.markdown,
    "reward_landscape_*.json": reward_landscape.markdown,
    "solvability_*.json": solvability.markdown,
    "fill_estimate_*.json": fill_estimate.markdown,
    "start_sweep_*.json": start_sweep.markdown,
    "scene_probe_*.json": scene_probe.markdown,
    "actor_probe_*.json": actor_probe.markdown,
    "pipeline_*.json": pipeline.markdown,
    "policy_cpu_pilots_*.json": pilot_table.markdown,
    "policy_cpu_water_curves.json": pilot_table.markdown,
    "ec2_*.json": ec2_fewshot.markdown,
    "ec2_*_ablation_*/ec2_*.json": ec2_fewshot.markdown,
}


def renderings(results_dir: str = "results", scale: str = "cpu") -> dict[Path, str]:
    """Each committed table's path and its text rendered now: the four policy tables, each part and every family."""
    out = {tables.table_path(results_dir, n, scale): render(results_dir, scale) for n, render in tables.TABLES.items()}
    for path in sorted(Path(results_dir).glob("*.json")):
        data = json.loads(path.read_text())
        if "train_configs" in data:
            out[path.with_suffix(".md")] = policy_results.markdown(data)
    for pattern, render in FAMILIES.items():
        for path in sorted(Path(results_dir).glob(pattern)):
            out[path.with_suffix(".md")] = render(json.loads(path.read_text()))
    return out


@dataclass
class RerenderConfig:
    results_dir: str = "results"
    scale: str = "cpu"
    check: bool = False


def rerender(cfg: RerenderConfig) -> None:
    stale = []
    for path, text in renderings(cfg.results_dir, cfg.scale).items():
        if not path.exists() or path.read_text() != text:
            stale.append(str(path))
            if not cfg.check:
                path.write_text(text)
                print(f"wrote {path}")
    if cfg.check and stale:
        raise DataToolsError(f"not their JSON rendered: {stale} (run ucmr-rerender)")


def main(argv: list[str] | None = None) -> int:
    from data_tools import cli

    return cli.run_cli(RerenderConfig, rerender, argv)


if __name__ == "__main__":
    raise SystemExit(main())
