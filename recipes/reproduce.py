"""Every policy table of the UCMR paper at one scale, from one command, resumable.

    ucmr-reproduce --scale cpu                       # all parts at CPU scale
    ucmr-reproduce --scale cpu --only '[table2_gaifo, table2_acgd]'
    ucmr-reproduce --scale paper --encoder_path ... --dataset_root ...   # reuse what exists

Protocol. A *part* is one `recipes.policy_results` experiment (a few variants x the seeds, on one
encoder) sized to run in <= 2 h on 2 cores at CPU scale; a table is assembled from its parts' JSON.
Each part's JSON records what decides its numbers (`fingerprint`: the data and encoder configs, every
variant's training config, the seeds and the test protocol). A part whose JSON under `--results_dir`
has the current fingerprint is skipped; any other part runs what is missing (every training run
resumes after a kill) and writes its JSON, markdown and curve as soon as it finishes: commit them
then. The dataset and the encoders are built (`data_<scale>.yaml`, `encoder_<scale>.yaml`,
`encoder_generic_<scale>.yaml`) only when a part that is run needs them, unless given.

Encoders: "ucmr" (the paper's), and "generic", what the paper calls "pretrained ResNet50": ImageNet
weights cannot be fetched here, so it is the offline stand-in of `encoder_generic_<scale>.yaml` (the
same network trained with SimSiam on the raw frames: no mixup, no audio labels); each table says so.
After the parts, `results/table2_<scale>_water.md` is rebuilt from whatever part JSON exists.

The second paper's table is the part "ec2": `ucmr-ec2` with `recipes/configs/ec2_fewshot_<scale>.yaml`
(its own resumable recipe, `recipes/ec2_fewshot.py`), up to date while `results/ec2_<scale>.json`
was written with that config.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import dataclasses
import json
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from recipes import policy_results
from recipes.parts import ENCODER_LABELS, OTHER_CUPS, PARTS, SCALES, TABLE2_PAPER, TASK, Part
from recipes.tables import write_tables
from ucmr_policy.encoders.checkpoint import saved_weights_fingerprint


@dataclass
class ReproduceConfig:
    scale: str = "cpu"
    only: list[str] = field(default_factory=list)  # part names (default: all)
    work_dir: str | None = None  # datasets, encoders and runs (default outputs/reproduce/<scale>)
    results_dir: str = "results"
    dataset_root: str | None = None  # an existing water dataset (skips collection)
    encoder_path: str | None = None  # an existing UCMR encoder (skips its training)
    generic_encoder_path: str | None = None
    parallel: int = 2
    dry_run: bool = False  # say what is up to date and what would run, run nothing
    strict: bool = False  # also rerun parts whose data an earlier labeler labelled (earlier_labeler)

    def __post_init__(self) -> None:
        problems = []
        if self.scale not in SCALES:
            problems.append(f"scale must be one of {SCALES}, got {self.scale!r}")
        unknown = [p for p in self.only if p not in PARTS and p not in RECIPE_PARTS]
        if unknown:
            problems.append(f"unknown part(s) {unknown}; parts: {[*PARTS, *RECIPE_PARTS]}")
        if self.parallel < 1:
            problems.append(f"parallel must be >= 1, got {self.parallel}")
        if problems:
            raise ValueError("; ".join(problems))

    @property
    def work(self) -> Path:
        return Path(self.work_dir or f"outputs/reproduce/{self.scale}")


def config_file(kind: str, scale: str) -> Path:
    return Path("recipes/configs") / f"{kind}_{scale}.yaml"


def data_config(scale: str) -> dict:
    from data_tools.collect import CollectConfig

    cfg = cli.parse_config(CollectConfig, [f"--config_path={config_file('data', scale)}", f"--tasks=[{TASK}]"])
    return _plain(cfg, drop=("root", "progress"))


def encoder_config(encoder: str, scale: str) -> dict:
    from recipes.train_encoder import TrainEncoderConfig

    kind = "encoder" if encoder == "ucmr" else "encoder_generic"
    cfg = cli.parse_config(TrainEncoderConfig, [f"--config_path={config_file(kind, scale)}"])
    return _plain(cfg, drop=("output_dir", "dataset", "progress", "resume", "num_threads", "cpu"))


def _plain(cfg, drop: tuple[str, ...]) -> dict:
    import dataclasses

    d = json.loads(json.dumps(dataclasses.asdict(cfg), default=str))
    for name in drop:
        d.pop(name, None)
    return d


def results_config(cfg: ReproduceConfig, part: Part, encoder_path: str, dataset_root: str):
    return policy_results.PolicyResultsConfig(
        train_config=str(config_file("policy", cfg.scale)),
        encoder_path=encoder_path,
        dataset_root=dataset_root,
        variants=list(part.variants),
        train_overrides=part.train_flags(cfg.results_dir, cfg.scale),
        runs_dir=str(cfg.work / part.runs),
        parallel=cfg.parallel,
        lerobot_eval_check=part.name == "table2_ours",
        generalization_cups=OTHER_CUPS if part.other_cups else [],
        out=str(part.out(cfg.results_dir, cfg.scale)),
        title=f"{part.title}, task {part.task} ({cfg.scale} scale; encoder: {ENCODER_LABELS[part.encoder]})",
        paper_best=dict(part.paper_best) or dict(TABLE2_PAPER.get(part.row, {})),  # the paper has no simple-CNN row
    )


def fingerprint(cfg: ReproduceConfig, part: Part) -> dict:
    """What decides a part's numbers; needs no dataset or encoder on disk (they follow from configs)."""
    rc = results_config(cfg, part, encoder_path="-", dataset_root="-")
    return {
        "data_config": data_config(cfg.scale),
        "encoder": part.encoder,
        "encoder_config": encoder_config(part.encoder, cfg.scale),
        **{k: v for k, v in policy_results.protocol(rc).items() if k not in ("title", "paper_best")},
    }


# Config fields added after parts were committed, with the value that means what those parts ran.
ADDED_FINGERPRINT_FIELDS = {("data_config", "scene"): "none", ("data_config", "audio_realism"): "clean"}


def with_added_fields(fp: dict) -> dict:
    """A recorded fingerprint with every later-added field set to what it meant then."""
    from ucmr_policy.rl.train import fill_added_fields
    from ucmr_policy.rl.train import with_added_fields as train_added

    out = fill_added_fields(fp, ADDED_FINGERPRINT_FIELDS)
    out["train_configs"] = {v: train_added(c) for v, c in out.get("train_configs", {}).items()}
    return out


# Labeler changes whose effect on the committed water parts' data was measured: the labels stored in
# the dataset those parts trained on, against the current labeler fitted on the same audio. A water
# part whose data an earlier labeler labelled counts as current unless --strict, as long as the
# evidence was measured with the current labeler's configuration; every table that uses it says so.
LABELER_CHANGE_EVIDENCE = "results/labeler_change_cpu_water.json"


def _labeler_name(labeler: dict) -> str:
    return "the formant labeler (v1)" if "resonance" not in labeler else "an earlier resonance labeler configuration"


def current_labeler(scale: str) -> dict:
    return data_config(scale)["labeler"]


def evidence_covers(current: dict) -> bool:
    """Whether the committed labeler-change evidence was measured with the labeler config `current`."""
    path = Path(LABELER_CHANGE_EVIDENCE)
    if not path.exists():
        return False
    return json.loads(path.read_text()).get("new_labeler_config") == current


def earlier_labeler(labeler: dict | None, part: Part, current: dict) -> dict | None:
    """The labeler config that labelled a water part's data, where it is not `current` (current_labeler)."""
    if labeler is None or part.task != TASK or labeler == current:
        return None
    return labeler


def up_to_date(cfg: ReproduceConfig, part: Part) -> bool:
    path = part.out(cfg.results_dir, cfg.scale).with_suffix(".json")
    landscape = part.landscape_report(cfg.results_dir, cfg.scale)
    if not path.exists() or (landscape is not None and not landscape.exists()):
        return False
    recorded = json.loads(path.read_text()).get("fingerprint")
    if recorded is None:
        return False
    recorded, current = with_added_fields(recorded), fingerprint(cfg, part)
    labeler = current["data_config"]["labeler"]
    if earlier_labeler(recorded["data_config"].get("labeler"), part, labeler) is not None:
        if cfg.strict or not evidence_covers(labeler):
            return False
        recorded["data_config"]["labeler"] = labeler
    return recorded == current


def _source(path: Path, data: dict, part: Part, scale: str) -> str:
    """A table's "From:" line for one part JSON; the labeler is the dataset's own where it was recorded."""
    line = f"`{path}` (`{data['command']}`)"
    recorded = data.get("dataset_labeler") or ((data.get("fingerprint") or {}).get("data_config") or {}).get("labeler")
    labeler = earlier_labeler(recorded, part, current_labeler(scale))
    if labeler is not None:
        line += f"; its data were labelled by {_labeler_name(labeler)}, accepted as current: {LABELER_CHANGE_EVIDENCE}"
    return line


class Inputs:
    """The datasets and encoders, built on first use (each stage resumes)."""

    def __init__(self, cfg: ReproduceConfig):
        self.cfg, self.timings = cfg, {}
        # --dataset_root / --encoder_path / --generic_encoder_path stand for the water task's
        self._datasets = {TASK: cfg.dataset_root}
        self._encoders = {("ucmr", TASK): cfg.encoder_path, ("generic", TASK): cfg.generic_encoder_path}

    def dataset(self, task: str) -> str:
        if self._datasets.get(task) is None:
            from data_tools.collect import CollectConfig, collect_task

            root = self.cfg.work / "datasets"
            ccfg = cli.parse_config(
                CollectConfig,
                [f"--config_path={config_file('data', self.cfg.scale)}", f"--tasks=[{task}]", f"--root={root}"],
            )
            start = time.perf_counter()
            self._datasets[task] = collect_task(ccfg, task)["root"]
            self.timings[f"collect_{task}_s"] = round(time.perf_counter() - start, 1)
        return self._datasets[task]

    def encoder(self, name: str, task: str) -> str:
        if self._encoders.get((name, task)) is None:
            from recipes import train_encoder

            kind = "encoder" if name == "ucmr" else "encoder_generic"
            out = self.cfg.work / (f"encoder_{name}" if task == TASK else f"encoder_{name}_{task}")
            ecfg = cli.parse_config(
                train_encoder.TrainEncoderConfig,
                [f"--config_path={config_file(kind, self.cfg.scale)}", f"--dataset.root={self.dataset(task)}",
                 f"--output_dir={out}"],
            )  # fmt: skip
            start = time.perf_counter()
            train_encoder.run(ecfg)
            self.timings[f"encoder_{name}_{task}_s"] = round(time.perf_counter() - start, 1)
            self._encoders[(name, task)] = str(out / "encoder")
        return self._encoders[(name, task)]


def dataset_labeler(root: str) -> dict:
    """The config of the labeler that labelled a dataset (a formant labeler's file has none: its version)."""
    from ucmr_policy.constants import LABELER_FILE

    saved = json.loads((Path(root) / LABELER_FILE).read_text())
    return saved.get("report", {}).get("config") or {"version": saved.get("version")}


def ensure_landscape(cfg: ReproduceConfig, part: Part, inputs: Inputs) -> None:
    """Write the part's reward landscape report (its ACGD success threshold, `Part.landscape`) where it is
    missing or was made on another build of its encoder; a report that names no build counts as another.
    A report written here plays no trained policy (none exists before the part's runs)."""
    path = part.landscape_report(cfg.results_dir, cfg.scale)
    if path is None:
        return
    encoder_path = inputs.encoder(part.encoder, part.task)
    build = saved_weights_fingerprint(encoder_path)
    if path.exists() and json.loads(path.read_text()).get("encoder_fingerprint") == build:
        return
    import torch

    from recipes import reward_landscape

    overrides = part.env_flags()
    argv = [f"--encoder_path={encoder_path}", f"--dataset_root={inputs.dataset(part.task)}",
            f"--train_config={config_file('policy', cfg.scale)}", f"--train_overrides=[{', '.join(overrides)}]",
            f"--out={path.with_suffix('')}"]  # fmt: skip
    print(f"writing {path} (ACGD's success threshold on encoder build {str(build)[:12]})", flush=True)
    start, threads = time.perf_counter(), torch.get_num_threads()
    try:
        reward_landscape.run(cli.parse_config(reward_landscape.RewardLandscapeConfig, argv), argv)
    finally:
        torch.set_num_threads(threads)  # it plays on one thread; the part's evaluation should not
    inputs.timings[f"landscape_{part.landscape}_s"] = round(time.perf_counter() - start, 1)


def run_part(cfg: ReproduceConfig, part: Part, inputs: Inputs) -> dict:
    built_before = dict(inputs.timings)
    ensure_landscape(cfg, part, inputs)
    rc = results_config(cfg, part, inputs.encoder(part.encoder, part.task), inputs.dataset(part.task))
    inputs_built = {k: v for k, v in inputs.timings.items() if k not in built_before}
    argv = [f"--{k}={v}" for k, v in (("scale", cfg.scale), ("only", f"[{part.name}]"))]
    start = time.perf_counter()
    results = policy_results.collect(rc)
    extra = {
        "fingerprint": fingerprint(cfg, part),
        "encoder_path": rc.encoder_path,
        "encoder_fingerprint": saved_weights_fingerprint(rc.encoder_path),
        "dataset_root": rc.dataset_root,
        "dataset_labeler": dataset_labeler(rc.dataset_root),
        "wall_s_this_call": round(time.perf_counter() - start, 1),
        "inputs_built_s": inputs_built,  # the dataset / encoder this part built first, not in wall_s_this_call
    }
    return policy_results.write(rc, results, argv, command="ucmr-reproduce " + shlex.join(argv), extra=extra)


# -- the EC² table: a recipe of its own ----------------------------------------------------------------
RECIPE_PARTS = ("ec2",)


def ec2_config(cfg: ReproduceConfig):
    from recipes.ec2_fewshot import EC2FewShotConfig

    path = f"--config_path=recipes/configs/ec2_fewshot_{cfg.scale}.yaml"
    return dataclasses.replace(cli.parse_config(EC2FewShotConfig, [path]), results_dir=cfg.results_dir)


def ec2_up_to_date(cfg: ReproduceConfig) -> bool:
    """`results/ec2_<scale>.json` exists and was written with the current config (its whole grid: the
    recipe writes the table only when every run of the grid is done)."""
    from recipes.ec2_fewshot import table_path

    ec2 = ec2_config(cfg)
    path = table_path(ec2)
    if not path.exists():
        return False
    saved = json.loads(path.read_text())["config"]
    now = json.loads(json.dumps(dataclasses.asdict(ec2)))
    ignore = ("progress", "results_dir")
    return {k: v for k, v in saved.items() if k not in ignore} == {k: v for k, v in now.items() if k not in ignore}


def run(cfg: ReproduceConfig) -> dict:
    wanted = cfg.only or [*PARTS, *RECIPE_PARTS]
    parts = [PARTS[p] for p in wanted if p in PARTS]
    status = {p.name: ("up to date" if up_to_date(cfg, p) else "to run") for p in parts}
    if "ec2" in wanted:
        status["ec2"] = "up to date" if ec2_up_to_date(cfg) else "to run"
    print(json.dumps({"scale": cfg.scale, "parts": status}, indent=1), flush=True)
    if cfg.dry_run:
        return status
    inputs = Inputs(cfg)
    for part in parts:
        if status[part.name] == "to run":
            print(f"running {part.name}", flush=True)
            run_part(cfg, part, inputs)
            status[part.name] = "done"
    if status.get("ec2") == "to run":
        from recipes import ec2_fewshot

        print("running ec2", flush=True)
        ec2_fewshot.run(ec2_config(cfg))
        status["ec2"] = "done"
    tables = write_tables(cfg.results_dir, cfg.scale)
    print(f"wrote {[str(t) for t in tables]}; inputs built this call: {inputs.timings}", flush=True)
    return status


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(ReproduceConfig, run, argv if argv is not None else sys.argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
