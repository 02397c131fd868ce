"""The results pipeline, declared for DVC: `dvc.yaml` is generated from this module (and checked against it
by a test), so the parts table in `recipes.parts` stays the one list of experiments.

    ucmr-dvc-stages            # rewrite dvc.yaml after adding a part, a stage or a module
    dvc repro cpu_tables       # run what cpu_tables needs that is stale, then render the tables
    ucmr-results-status        # which committed results are current, and why not (no outputs/ needed)

Every stage lists, as `deps`, the source files its command can execute (the import closure of its entry
modules inside this repository, found from the source, function-level imports included) and the data it
reads; as `params`, the YAML configs it is run with (whole files: every key counts); as `outs`, what it
writes. Results under `results/` are committed, so they are `cache: false`; datasets, encoders and runs under
`outputs/` are rebuilt where missing (`persist: true`, so a killed stage resumes instead of starting over).
"""

from __future__ import annotations

import ast
import shlex
from dataclasses import dataclass
from pathlib import Path

import yaml

from data_tools.schema import DataToolsError
from recipes.parts import (
    PARTS,
    SCALES,
    Part,
    config,
    dataset_dir,
    encoder_dir,
    encoder_run,
    landscape_path,
    work,
)

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("ucmr_policy", "data_tools", "recipes", "lerobot_policy_ucmr")


# -- code deps: the import closure of a stage's entry modules ----------------------------------------------
def module_file(module: str) -> Path | None:
    """The source file of a module of this repository (a package's __init__.py), or None for others."""
    if module.split(".")[0] not in PACKAGES:
        return None
    base = REPO / Path(*module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.exists():
            return candidate
    return None


def _imported(path: Path, module: str) -> set[str]:
    """Modules `path` imports anywhere (functions included), with `from a import b` counted as a.b too."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, base] if base else parent)
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names}
    # a module also runs every package __init__ above it
    return found | {".".join(m.split(".")[:i]) for m in list(found) for i in range(1, m.count(".") + 1)}


def code_closure(entries: tuple[str, ...]) -> list[str]:
    """Repository-relative source files reachable by imports from `entries`, sorted."""
    seen: dict[str, Path] = {}
    todo = list(entries)
    while todo:
        module = todo.pop()
        if module in seen or (path := module_file(module)) is None:
            continue
        seen[module] = path
        todo += sorted(_imported(path, module) - seen.keys())
    return sorted({str(p.relative_to(REPO)) for p in seen.values()})


# -- the stages -------------------------------------------------------------------------------------------
def _stage(cmd: list[str], entries: tuple[str, ...], params=(), deps=(), outs=(), persist=()) -> dict:
    stage: dict = {"cmd": shlex.join(cmd), "deps": [*code_closure(entries), *deps]}
    if params:
        stage["params"] = [{p: None} for p in params]
    stage["outs"] = [{o: {"cache": False}} for o in outs] + [{o: {"cache": False, "persist": True}} for o in persist]
    return stage


def _landscapes() -> dict[str, Part]:
    """The reward landscapes the parts read ACGD's success threshold from (`Part.landscape`), each with the
    first part that reads it (their encoder, task and env are the same)."""
    out: dict[str, Part] = {}
    for part in PARTS.values():
        if part.landscape:
            out.setdefault(part.landscape, part)
    return out


def _target_landscapes() -> dict[str, Part]:
    """One landscape per quantitative target (named `quantitative_<percent>`), with the part that pours to it:
    no part reads them; they are the evidence for the reward's audio terms at each target (issue 29)."""
    return {
        f"{part.task}_{round(100 * part.target_fraction)}": part
        for part in PARTS.values()
        if part.target_fraction is not None and part.landscape is None
    }


def part_outs(part: Part, scale: str) -> list[str]:
    out = part.out("results", scale)
    return [str(out.with_suffix(s)) for s in (".json", ".md", ".png")]


def stages(scale: str) -> dict[str, dict]:
    s: dict[str, dict] = {}
    tasks = sorted({p.task for p in PARTS.values()})
    for task in tasks:
        s[f"{scale}_dataset_{task}"] = _stage(
            ["ucmr-collect", f"--config_path={config('data', scale)}", f"--tasks=[{task}]",
             f"--root={work(scale)}/datasets"],
            ("data_tools.collect",), params=[config("data", scale)], persist=[dataset_dir(scale, task)],
        )  # fmt: skip
    encoders = sorted({(p.encoder, p.task) for p in PARTS.values()})
    for encoder, task in encoders:
        kind = "encoder" if encoder == "ucmr" else "encoder_generic"
        s[f"{scale}_encoder_{encoder}_{task}"] = _stage(
            ["ucmr-train-encoder", f"--config_path={config(kind, scale)}",
             f"--dataset.root={dataset_dir(scale, task)}", f"--output_dir={encoder_run(scale, encoder, task)}"],
            ("recipes.train_encoder",), params=[config(kind, scale)], deps=[dataset_dir(scale, task)],
            persist=[encoder_run(scale, encoder, task)],
        )  # fmt: skip
    for name, part in _landscapes().items():
        out, encoder, task = str(landscape_path("results", scale, name).with_suffix("")), part.encoder, part.task
        s[f"{scale}_landscape_{name}"] = _stage(
            ["ucmr-reward-landscape", f"--encoder_path={encoder_dir(scale, encoder, task)}",
             f"--dataset_root={dataset_dir(scale, task)}", f"--train_config={config('policy', scale)}",
             f"--train_overrides=[{', '.join(part.env_flags())}]", f"--out={out}"],
            ("recipes.reward_landscape",), params=[config("policy", scale)],
            deps=[dataset_dir(scale, task), encoder_dir(scale, encoder, task)], outs=[f"{out}.json", f"{out}.md"],
        )  # fmt: skip
    for name, part in _target_landscapes().items():  # the audio terms' evidence at each quantitative target
        out, encoder, task = str(landscape_path("results", scale, name).with_suffix("")), part.encoder, part.task
        solvability = REPO / "results" / f"solvability_{scale}_{name}.json"  # its beam-found successes, where run
        extra = [f"--solvability={solvability.relative_to(REPO)}"] if solvability.exists() else []
        s[f"{scale}_landscape_{name}"] = _stage(
            ["ucmr-reward-landscape", f"--encoder_path={encoder_dir(scale, encoder, task)}",
             f"--dataset_root={dataset_dir(scale, task)}", f"--train_config={config('policy', scale)}",
             f"--train_overrides=[{', '.join(part.env_flags())}]", "--random_episodes=80", "--uniform_episodes=40",
             *extra, f"--out={out}"],
            ("recipes.reward_landscape",), params=[config("policy", scale)],
            deps=[dataset_dir(scale, task), encoder_dir(scale, encoder, task), *[str(solvability.relative_to(REPO))
                  for _ in extra]], outs=[f"{out}.json", f"{out}.md"],
        )  # fmt: skip
    for part in PARTS.values():
        deps = [dataset_dir(scale, part.task), encoder_dir(scale, part.encoder, part.task)]
        if part.landscape:
            deps.append(str(part.landscape_report("results", scale)))
        s[f"{scale}_part_{part.name}"] = _stage(
            ["ucmr-reproduce", f"--scale={scale}", f"--part={part.name}"],
            ("recipes.reproduce", "recipes.train_policy", "recipes.eval_policy"),
            params=[config("policy", scale)], deps=deps, outs=part_outs(part, scale),
        )  # fmt: skip
    s[f"{scale}_table1"] = _stage(
        ["ucmr-table1", f"--config_path={config('table1', scale)}", f"--dataset.root={dataset_dir(scale, 'water')}"],
        ("recipes.table1",), params=[config("encoder", scale)],
        deps=[config("table1", scale), dataset_dir(scale, "water")],  # a YAML with !include: a file dep
        outs=[f"results/table1_{scale}_sim_water.json", f"results/table1_{scale}_sim_water.md"],
    )  # fmt: skip
    s[f"{scale}_ec2"] = _stage(
        ["ucmr-ec2", f"--config_path={config('ec2_fewshot', scale)}",
         f"--ucmr_encoder_path={encoder_dir(scale, 'ucmr', 'water')}"],
        ("recipes.ec2_fewshot",), params=[config("ec2_fewshot", scale), config("ec2", scale)],
        deps=[encoder_dir(scale, "ucmr", "water")], outs=[f"results/ec2_{scale}.json", f"results/ec2_{scale}.md"],
        persist=[f"results/ec2_{scale}_runs"],
    )  # fmt: skip
    from recipes.tables import TABLES, table_path

    part_json = [str(p.out("results", scale).with_suffix(".json")) for p in PARTS.values()]
    landscapes = sorted({str(p.landscape_report("results", scale)) for p in PARTS.values() if p.landscape})
    s[f"{scale}_tables"] = _stage(
        ["ucmr-render-tables", f"--scale={scale}"], ("recipes.tables",), deps=[*part_json, *landscapes],
        outs=[str(table_path("results", name, scale)) for name in TABLES],
    )  # fmt: skip
    return s


def dvc_yaml() -> str:
    body = {"stages": {name: stage for scale in SCALES for name, stage in stages(scale).items()}}
    header = "# Generated by `ucmr-dvc-stages` from recipes/dvc_stages.py: edit that, not this file.\n"
    return header + yaml.safe_dump(body, sort_keys=False, width=120)


@dataclass
class DvcStagesConfig:
    check: bool = False  # only say whether dvc.yaml is what this module declares (exit 2 if not)


def write(cfg: DvcStagesConfig) -> None:
    path, text = REPO / "dvc.yaml", dvc_yaml()
    if cfg.check:
        if not path.exists() or path.read_text() != text:
            raise DataToolsError(f"{path} is not what recipes/dvc_stages.py declares: run ucmr-dvc-stages")
        print(f"{path} is current")
        return
    path.write_text(text)
    print(f"wrote {path}")


def main(argv: list[str] | None = None) -> int:
    from data_tools import cli

    return cli.run_cli(DvcStagesConfig, write, argv)


if __name__ == "__main__":
    raise SystemExit(main())
