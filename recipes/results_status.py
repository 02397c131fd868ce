"""Which committed results are current, and why not: `ucmr-results-status`, from a fresh clone.

    ucmr-results-status                 # a table: each committed result, current or stale, and why
    ucmr-results-status --json true     # the same as JSON

DVC owns the graph (`dvc.yaml`, from `recipes.dvc_stages`) and the record of what each stage ran with
(`dvc.lock`: content hashes of its code and data, the values of its params, its command). A fresh clone
lacks `outputs/` (datasets, encoders, runs), which `dvc status` would call deleted; here they count as
reproducible: a stage's own verdict asks DVC about its command, its params, its code and committed inputs
and its committed outputs, and skips the intermediate outputs it reads or writes; an intermediate is
judged by the stage that makes it instead, so a result is current when every stage upstream of it is.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from data_tools.schema import DataToolsError

REPO = Path(__file__).resolve().parents[1]
INTERMEDIATE = "outputs/"  # never committed: rebuilt by its stage where missing


@dataclass
class ResultsStatusConfig:
    root: str = str(REPO)  # the checkout to judge
    json: bool = False


def _describe(path: str, change) -> str:
    if isinstance(change, dict):  # a params file: {key: modified | new | deleted}
        return f"params {path}: " + ", ".join(f"{k} {v}" for k, v in sorted(change.items()))
    return f"{path} {change}"


def own_reasons(stage, recorded: bool) -> list[str]:
    """Why DVC would rerun `stage`, its intermediate outputs left out (they are judged upstream)."""
    if not recorded:
        return ["not in dvc.lock: no pipeline run has recorded what it was made from"]
    reasons = ["command changed"] if stage.cmd_changed else []
    for dep in stage.deps:
        if not dep.def_path.startswith(INTERMEDIATE):
            reasons += [_describe(path, change) for path, change in dep.status().items()]
    for out in stage.outs:
        if not out.def_path.startswith(INTERMEDIATE):
            reasons += [f"output {path} {change}" for path, change in out.status().items()]
    return reasons


def committed(root: Path) -> set[str]:
    out = subprocess.run(["git", "ls-files", "results"], cwd=root, capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def report(root: str | Path = REPO) -> dict:
    """{"stages": {name: {"current", "reasons", "outs"}} for each stage with a committed output,
    "undeclared": committed result files no stage writes}."""
    try:
        from dvc.repo import Repo
    except ImportError as err:
        raise DataToolsError("the results pipeline needs dvc: pip install -e '.[pipeline]'") from err

    root = Path(root)
    lock_path = root / "dvc.lock"
    recorded = set((yaml.safe_load(lock_path.read_text()) or {}).get("stages", {})) if lock_path.exists() else set()
    with Repo(str(root)) as repo:
        stages = {stage.name: stage for stage in repo.index.stages}
        producer = {out.def_path: name for name, stage in stages.items() for out in stage.outs}
        own = {name: own_reasons(stage, name in recorded) for name, stage in stages.items()}
        upstream = {  # a dependency inside a stage's output (an encoder inside its run folder) is that stage's
            name: sorted({maker for d in stage.deps for out, maker in producer.items() if _within(d.def_path, out)})
            for name, stage in stages.items()
        }

    verdicts: dict[str, list[str]] = {}

    def reasons(name: str) -> list[str]:
        if name not in verdicts:
            verdicts[name] = own[name] + [f"upstream {u} is stale" for u in upstream[name] if reasons(u)]
        return verdicts[name]

    files = committed(root)
    declared = {path for path in producer if path.startswith("results/")}
    result = {"stages": {}, "undeclared": sorted(f for f in files if not any(_within(f, d) for d in declared))}
    for name, stage in stages.items():
        outs = [o.def_path for o in stage.outs if any(_within(f, o.def_path) for f in files)]
        if outs:
            result["stages"][name] = {"current": not reasons(name), "reasons": reasons(name), "outs": outs}
    return result


def _within(path: str, out: str) -> bool:
    return path == out or path.startswith(out.rstrip("/") + "/")


def markdown(result: dict) -> str:
    stages = result["stages"]
    current = sum(s["current"] for s in stages.values())
    lines = [
        f"{current} of {len(stages)} stages with committed results are current.",
        "",
        "| stage | verdict | why | results |",
        "|---|---|---|---|",
    ]
    for name, s in stages.items():
        why = "; ".join(s["reasons"]) or "-"
        lines.append(f"| {name} | {'current' if s['current'] else 'stale'} | {why} | {', '.join(s['outs'])} |")
    if result["undeclared"]:
        lines += ["", "Committed results no stage of dvc.yaml writes (studies run by the command in their JSON):", ""]
        lines += [f"- {path}" for path in result["undeclared"]]
    return "\n".join(lines) + "\n"


def run(cfg: ResultsStatusConfig) -> dict:
    result = report(cfg.root)
    print(json.dumps(result, indent=1) if cfg.json else markdown(result), end="")
    return result


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(ResultsStatusConfig, run, argv if argv is not None else sys.argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
