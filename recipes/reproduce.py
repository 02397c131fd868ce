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

import numpy as np

from recipes import against_paper, policy_results
from ucmr_policy.encoders.checkpoint import saved_weights_fingerprint

SCALES = ("cpu", "paper")
TASK = "water"
OTHER_CUPS = ["blue_tall", "green_wide"]  # the generalization test (Table II)
ENCODER_LABELS = {
    "ucmr": "UCMR",
    "generic": "generic stand-in for pretrained ResNet50 (SimSiam on unmixed frames, no audio labels)",
}
ROW_LABELS = {
    "ucmr": "UCMR",
    "generic": "generic (ResNet50 stand-in)",
    "simple_cnn": "simple CNN, end to end (reward through UCMR)",
}


@dataclass(frozen=True)
class Part:
    name: str
    variants: tuple[str, ...]
    encoder: str = "ucmr"
    title: str = ""
    other_cups: bool = False
    task: str = TASK  # each task has its own dataset and encoders
    target_fraction: float | None = None  # quantitative pouring
    policy_encoder: str = "frozen"  # "simple_cnn": the actor and critic train their own CNN end to end
    paper_best: tuple[tuple[str, float], ...] = ()  # variant -> the paper's best success %, when not Table II's
    stem: str | None = None  # results/<stem>_<scale>_<task>; default the name (never a table's own file)
    # ACGD's success threshold is a cosine of the features its reward sees through: one chosen on another
    # encoder, or on another build of this one, may never be reached (then its curriculum never leaves the
    # demos' ends). A part naming a `landscape` reads its threshold from that `recipes.reward_landscape`
    # report on validation episodes, `<results_dir>/reward_landscape_<scale>_<landscape>.json`, which
    # `ensure_landscape` writes first where it is missing or was made on another build; without one the
    # policy config's threshold holds (chosen on the encoder of the committed UCMR water parts).
    landscape: str | None = None

    def landscape_report(self, results_dir: str, scale: str) -> Path | None:
        return None if self.landscape is None else against_paper.landscape_path(results_dir, scale, self.landscape)

    def own_success_flags(self, results_dir: str, scale: str) -> list[str]:
        path = self.landscape_report(results_dir, scale)
        if path is None:
            return []
        if not path.exists():
            raise FileNotFoundError(
                f"part {self.name}: ACGD's success threshold is read from {path}, which is missing; "
                f"ucmr-reproduce --scale {scale} --only '[{self.name}]' writes it before the part's runs"
            )
        threshold = json.loads(path.read_text())["own_success_signal"]["threshold"]
        return [f"--curriculum.success_image_sim={threshold}"]

    def out(self, results_dir: str, scale: str) -> Path:
        return Path(results_dir) / f"{self.stem or self.name}_{scale}_{self.task}"

    @property
    def row(self) -> str:
        """Its row of Table II: the encoder the policy looks through."""
        return "simple_cnn" if self.policy_encoder == "simple_cnn" else self.encoder

    @property
    def runs(self) -> str:
        """Where its training runs live: runs of the same task, encoders and target share a folder."""
        suffix = "_simple_cnn" if self.policy_encoder == "simple_cnn" else ""
        suffix += "" if self.task == TASK else f"_{self.task}"
        if self.target_fraction is not None:
            suffix += f"_{round(100 * self.target_fraction)}"
        return f"runs_{self.encoder}{suffix}"

    def env_flags(self) -> list[str]:
        """The env of its task (what its reward landscape is measured on)."""
        flags = [] if self.task == TASK else [f"--env.task={self.task}"]
        if self.target_fraction is not None:
            flags.append(f"--env.target_fraction={self.target_fraction}")
        return flags

    def train_flags(self, results_dir: str, scale: str) -> list[str]:
        flags = self.env_flags()
        if self.policy_encoder != "frozen":
            flags.append(f"--policy_encoder={self.policy_encoder}")
        return flags + self.own_success_flags(results_dir, scale)


# Fig. 9 (quantitative, success within +-5 ml) and Table IV (sand): best success %
PAPER_QUANTITATIVE = {0.1: (86.13, 55.45), 0.5: (84.16, 50.50), 1.0: (85.15, 47.52)}  # multimodal, image only
PAPER_SAND = (("self_bc", 81.19), ("acgd_no_self_bc", 45.54))


PARTS = {
    p.name: p
    for p in (
        # "ours" on the UCMR encoder is the policy result itself (results/policy_<scale>_water)
        Part(
            "table2_ours",
            ("self_bc", "no_self_bc"),
            title="Table II, ours: Self-BC ablation",
            other_cups=True,
            stem="policy",
        ),
        Part("table2_acgd", ("acgd_self_bc", "acgd_no_self_bc"), title="Table II, ACGD", other_cups=True),
        Part("table2_gaifo", ("gaifo_self_bc", "gaifo_no_self_bc"), title="Table II, GAIfO", other_cups=True),
        Part("table2_generic_ours", ("self_bc", "no_self_bc"), "generic", "Table II, ours on the generic encoder"),
        Part(
            "table2_generic_acgd",
            ("acgd_self_bc", "acgd_no_self_bc"),
            "generic",
            "Table II, ACGD, generic encoder",
            landscape="water_generic",
        ),
        Part("table2_generic_gaifo", ("gaifo_self_bc", "gaifo_no_self_bc"), "generic", "Table II, GAIfO, generic"),
        Part(
            "table2_cnn_ours",
            ("self_bc", "no_self_bc"),
            title="Table II, ours on a simple CNN trained end to end",
            policy_encoder="simple_cnn",
        ),
        Part(
            "table2_cnn_acgd",
            ("acgd_self_bc", "acgd_no_self_bc"),
            title="Table II, ACGD on a simple CNN, end to end",
            policy_encoder="simple_cnn",
            landscape="water_ucmr",  # its reward sees through the UCMR encoder this command builds
        ),
        # table3_<scale>_water.md is Table III itself: the part writes beside it, not over it
        Part(
            "table3",
            ("image_reward_self_bc", "audio_reward_self_bc"),
            title="Table III, one-modality rewards",
            stem="table3_single_modal",
        ),
        *(
            Part(
                f"fig9_quantitative_{round(100 * f)}",
                ("self_bc", "image_reward_self_bc"),
                title=f"Fig. 9, quantitative pouring to {round(100 * f)} % (+-5 ml): multimodal vs image-only reward",
                task="quantitative",
                target_fraction=f,
                paper_best=(("self_bc", PAPER_QUANTITATIVE[f][0]), ("image_reward_self_bc", PAPER_QUANTITATIVE[f][1])),
            )
            for f in sorted(PAPER_QUANTITATIVE)
        ),
        Part(
            "table4_sand",
            ("self_bc", "acgd_no_self_bc"),
            title="Table IV, pouring sand",
            task="sand",
            paper_best=PAPER_SAND,
            landscape="sand",
        ),
    )  # fmt: skip
}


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


# -- Table II from the parts ---------------------------------------------------------------------
TABLE2_COLUMNS = ("self_bc", "no_self_bc", "acgd_self_bc", "acgd_no_self_bc", "gaifo_self_bc", "gaifo_no_self_bc")
TABLE2_PAPER = {"ucmr": policy_results.PAPER_BEST, "generic": dict.fromkeys(TABLE2_COLUMNS, 0.0)}


def _cell(runs: list[dict] | None, key, applies: bool = True) -> str:
    if not applies:
        return "-"
    if not runs:
        return "not run"
    values = np.array([key(r) for r in runs], float) * 100
    return f"{values.mean():.1f} ± {values.std():.1f}"


def applies(row: str, variant: str) -> bool:
    """GAIfO's discriminator reads the policy's features: it has no end-to-end CNN row."""
    return not (row == "simple_cnn" and variant.startswith("gaifo"))


def table2_markdown(results_dir: str, scale: str) -> str:
    """Table II from the part JSONs (pure: reads only them): best validation success, the paper's measure,
    and the final policy's test success beside it."""
    runs: dict[str, dict[str, list[dict]]] = {row: {} for row in ROW_LABELS}
    sources, parts = [], {}
    for part in PARTS.values():
        path = part.out(results_dir, scale).with_suffix(".json")
        if part.name.startswith("table2") and path.exists():
            data = json.loads(path.read_text())
            runs[part.row].update(data["runs"])
            sources.append(_source(path, data, part, scale))
            parts[part.name] = data
    header = "| encoder | measure | " + " | ".join(TABLE2_COLUMNS) + " |"
    lines = [
        f"# Table II at {scale} scale: pouring water, best and final success % (mean ± std over seeds)",
        "",
        "Best: the best validation success during training (the paper's measure); final: the final policy on",
        "the test seeds. Methods: ours (multimodal reward), ACGD (image reward, demo-state curriculum with its",
        "own-reward success signal), GAIfO (discriminator reward); each with and without Self-BC.",
        f"Encoders: UCMR; {ENCODER_LABELS['generic']} (ImageNet weights cannot be fetched here); a simple",
        "3-layer CNN trained end to end with the policy (its reward still sees through UCMR; not in the paper's",
        "table, GAIfO needs a frozen encoder).",
        "",
        header,
        "|---|---|" + "--:|" * len(TABLE2_COLUMNS),
    ]
    measures = {"best": lambda r: r["best_val_success"], "final": lambda r: r["test"]["success_rate"]}
    for enc, label in ROW_LABELS.items():
        got = runs[enc]
        for name, key in measures.items():
            cells = [_cell(got.get(c), key, applies(enc, c)) for c in TABLE2_COLUMNS]
            lines.append(f"| {label} | {name} | " + " | ".join(cells) + " |")
        paper = TABLE2_PAPER.get(enc)
        if paper:
            lines.append(f"| {label} | paper best | " + " | ".join(f"{paper[c]}" for c in TABLE2_COLUMNS) + " |")
    general = runs["ucmr"]
    cells = []
    for c in TABLE2_COLUMNS:
        got = general.get(c)
        if got and all("test_other_cups" in r for r in got):
            cells.append(_cell(got, lambda r: np.mean([v["success_rate"] for v in r["test_other_cups"].values()])))
        else:
            cells.append("-" if not policy_results.has_self_bc(c) else "not run")
    lines.append("| UCMR | generalization (final, two new cups) | " + " | ".join(cells) + " |")
    lines.append(
        "| UCMR | generalization, paper best | "
        + " | ".join(str(policy_results.PAPER_GENERALIZATION.get(c, "-")) for c in TABLE2_COLUMNS)
        + " |"
    )
    lines += against_paper.table2_section(runs, results_dir, scale, _part(results_dir, scale, "table3")[0])
    lines += encoder_builds_section(parts)
    lines += acgd_thresholds_section(parts, results_dir, scale)
    lines += ["", WALL_TIME_HEADER, "", *[_wall_time(name, data) for name, data in parts.items()]]
    lines += ["", "From:", "", *[f"- {s}" for s in sources]]
    return "\n".join(lines) + "\n"


def _part(results_dir: str, scale: str, name: str) -> tuple[dict, str | None, dict | None]:
    """A part's runs, its "From:" line and its whole JSON; ({}, None, None) when it has not run."""
    path = PARTS[name].out(results_dir, scale).with_suffix(".json")
    if not path.exists():
        return {}, None, None
    data = json.loads(path.read_text())
    return data["runs"], _source(path, data, PARTS[name], scale), data


def table3_markdown(results_dir: str, scale: str) -> str:
    """Table III from the part JSONs: the multimodal reward (Table II's ours with Self-BC) vs one modality."""
    ours, ours_src, _ = _part(results_dir, scale, "table2_ours")
    single, single_src, _ = _part(results_dir, scale, "table3")
    rows = [
        ("multimodal (Eq. 4)", ours.get("self_bc"), policy_results.PAPER_BEST["self_bc"]),
        ("image only", single.get("image_reward_self_bc"), policy_results.PAPER_SINGLE_MODAL),
        ("audio only", single.get("audio_reward_self_bc"), policy_results.PAPER_SINGLE_MODAL),
    ]
    lines = [
        f"# Table III at {scale} scale: reward ablation, pouring water, UCMR encoder, with Self-BC",
        "",
        "Best: best validation success during training (the paper's measure); final: the final policy on the",
        "test seeds; mean ± std over seeds. The paper reports one single-modal number without saying which",
        "modality it kept; it stands beside both.",
        "",
        "| reward | best % | final % | paper best % |",
        "|---|--:|--:|--:|",
    ]
    for label, runs, paper in rows:
        best = _cell(runs, lambda r: r["best_val_success"])
        final = _cell(runs, lambda r: r["test"]["success_rate"])
        lines.append(f"| {label} | {best} | {final} | {paper} |")
    lines += against_paper.table3_section(ours.get("self_bc"), single, results_dir, scale)
    lines += ["", "From:", "", *[f"- {s}" for s in (ours_src, single_src) if s]]
    return "\n".join(lines) + "\n"


WALL_TIME_HEADER = ("Wall time per part (its runs summed, 2 side by side on 2 cores; a median run far below the mean "
                    "marks runs slowed by other work on the machine):")  # fmt: skip


def _wall_time(name: str, data: dict) -> str:
    run_s = [r.get("train_s", 0.0) for v in data["runs"].values() for r in v]
    line = f"- {name}: {sum(run_s) / 60:.0f} min of runs"
    if run_s:
        line += f" (median run {np.median(run_s) / 60:.0f} min)"
    if "wall_s_this_call" in data:
        line += f"; the call that wrote it {data['wall_s_this_call'] / 60:.0f} min"
    if built := data.get("inputs_built_s"):
        line += ", after building " + ", ".join(f"{k.removesuffix('_s')} ({v / 60:.0f} min)" for k, v in built.items())
    return line


def encoder_builds_section(parts: dict[str, dict]) -> list[str]:
    """Where a table's parts used more than one build of the same encoder config (rebuilt in a later
    session, whose outputs/ did not survive), which part used which: a gap between such parts includes
    the rebuild's. A build is its path and weights fingerprint; parts from before fingerprints were
    recorded count as one unfingerprinted build per path."""
    builds: dict[str, dict[tuple, list[str]]] = {}
    for name, data in parts.items():
        key = (data.get("encoder_path"), data.get("encoder_fingerprint"))
        builds.setdefault(PARTS[name].encoder, {}).setdefault(key, []).append(name)
    lines = []
    for encoder, by_build in builds.items():
        if len(by_build) < 2:
            continue
        used = "; ".join(
            f"`{path}` ({f'weights {fp[:12]}' if fp else 'weights not fingerprinted'}): {', '.join(names)}"
            for (path, fp), names in by_build.items()
        )
        lines.append(f"- {ROW_LABELS[encoder]}: {used}")
    if not lines:
        return []
    return ["", "Encoder builds: these parts ran on different builds of the same encoder config (rebuilt on a "
            "dataset collected again and labelled by the labeler of its time), so a gap between them includes "
            "the rebuild's:", "", *lines]  # fmt: skip


def acgd_thresholds_section(parts: dict[str, dict], results_dir: str, scale: str) -> list[str]:
    """The success threshold each ACGD part's curriculum ran with, and how well it told success from failure
    on validation episodes where the report it was chosen from is committed (its `own_success_signal`)."""
    lines = []
    for name, data in parts.items():
        part = PARTS[name]
        configs = [data.get("train_configs", {}).get(v) for v in part.variants if v.startswith("acgd")]
        if not configs or configs[0] is None:
            continue
        threshold = configs[0]["curriculum"]["success_image_sim"]
        report = part.landscape_report(results_dir, scale) or against_paper.landscape_path(results_dir, scale, TASK)
        line = f"- {name}: {threshold}"
        signal = json.loads(report.read_text()).get("own_success_signal") if report.exists() else None
        if signal and signal["threshold"] == threshold:
            line += (f" (balanced accuracy {100 * signal['balanced_accuracy']:.0f} %; it calls "
                     f"{100 * signal['true_positive_rate']:.0f} % of the successful and "
                     f"{100 * (1 - signal['true_negative_rate']):.0f} % of the failed episodes successful; "
                     f"`{report}`)")  # fmt: skip
        lines.append(line)
    if not lines:
        return []
    return ["", "ACGD's success threshold (its curriculum counts an episode as a success when the last step's image",
            "similarity to the demos reaches it; chosen on validation episodes, in the features of the encoder its",
            "reward uses):", "", *lines]  # fmt: skip


def _rows_table(title: str, header: str, rows: list[tuple[str, list[dict] | None, float]], sources,
                ordering: list[str], parts: dict[str, dict], results_dir: str, scale: str) -> str:  # fmt: skip
    lines = [
        f"# {title}",
        "",
        "Best: best validation success during training (the paper's measure); final: the final policy on the",
        "test seeds; mean ± std over seeds.",
        "",
        f"| {header} | best % | final % | paper best % |",
        "|---|--:|--:|--:|",
    ]
    for label, runs, paper in rows:
        best = _cell(runs, lambda r: r["best_val_success"])
        final = _cell(runs, lambda r: r["test"]["success_rate"])
        lines.append(f"| {label} | {best} | {final} | {paper} |")
    lines += ordering
    lines += encoder_builds_section(parts)
    lines += acgd_thresholds_section(parts, results_dir, scale)
    if parts:
        lines += ["", WALL_TIME_HEADER, "", *[_wall_time(name, data) for name, data in parts.items()]]
    lines += ["", "From:", "", *[f"- {s}" for s in sources if s]]
    return "\n".join(lines) + "\n"


def _row_pairs(rows: list[tuple[str, list[dict] | None, float]]) -> list[tuple]:
    """Consecutive rows (a, b) as the comparisons `against_paper.pairs_section` reads: the paper has a above b."""
    return [(a, b, runs_a, runs_b, paper_a, paper_b)
            for (a, runs_a, paper_a), (b, runs_b, paper_b) in zip(rows[::2], rows[1::2])]  # fmt: skip


def fig9_markdown(results_dir: str, scale: str) -> str:
    """Quantitative pouring (success: within +-5 ml of the target) from the three fig9 parts."""
    rows, sources, parts, reasons, unmeasured = [], [], {}, [], []
    for f, (multi, image) in sorted(PAPER_QUANTITATIVE.items()):
        name, target = f"fig9_quantitative_{round(100 * f)}", f"{round(100 * f)} %"
        runs, src, data = _part(results_dir, scale, name)
        rows += [(f"{target}, multimodal", runs.get("self_bc"), multi),
                 (f"{target}, image only", runs.get("image_reward_self_bc"), image)]  # fmt: skip
        sources.append(src)
        if data is not None:
            parts[name] = data
            pct = str(round(100 * f))
            found = against_paper.search_reason("quantitative", results_dir, scale, pct)
            reasons += [*against_paper.unsolvable_reason("quantitative", results_dir, scale, pct), *found]
            unmeasured += [] if found else [target]
    if reasons:
        if unmeasured:
            reasons.append(f"*{' and '.join(unmeasured)}:* the search has not been measured at "
                           f"{'these targets' if len(unmeasured) > 1 else 'this target'}.")  # fmt: skip
    return _rows_table(
        f"Fig. 9 at {scale} scale: quantitative pouring to 10 / 50 / 100 % of the 200 ml cup, with Self-BC",
        "target, reward", rows, sources, against_paper.pairs_section(_row_pairs(rows), reasons), parts,
        results_dir, scale,
    )  # fmt: skip


def table4_markdown(results_dir: str, scale: str) -> str:
    runs, src, data = _part(results_dir, scale, "table4_sand")
    paper = dict(PAPER_SAND)
    rows = [("ours with Self-BC", runs.get("self_bc"), paper["self_bc"]),
            ("ACGD without Self-BC", runs.get("acgd_no_self_bc"), paper["acgd_no_self_bc"])]  # fmt: skip
    reasons = [*against_paper.unsolvable_reason("sand", results_dir, scale),
               *against_paper.search_reason("sand", results_dir, scale)]  # fmt: skip
    ordering = against_paper.pairs_section(_row_pairs(rows), reasons)
    return _rows_table(f"Table IV at {scale} scale: pouring sand, UCMR encoder", "method", rows, [src], ordering,
                       {"table4_sand": data} if data else {}, results_dir, scale)  # fmt: skip


TABLES = {"table2": table2_markdown, "table3": table3_markdown, "fig9": fig9_markdown, "table4": table4_markdown}
TABLE_TASKS = {"table2": TASK, "table3": TASK, "fig9": "quantitative", "table4": "sand"}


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


def table_path(results_dir: str, name: str, scale: str) -> Path:
    return Path(results_dir) / f"{name}_{scale}_{TABLE_TASKS[name]}.md"


def write_tables(cfg: ReproduceConfig) -> list[Path]:
    written = []
    for name, render in TABLES.items():
        out = table_path(cfg.results_dir, name, cfg.scale)
        out.write_text(render(cfg.results_dir, cfg.scale))
        written.append(out)
    return written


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
    tables = write_tables(cfg)
    print(f"wrote {[str(t) for t in tables]}; inputs built this call: {inputs.timings}", flush=True)
    return status


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(ReproduceConfig, run, argv if argv is not None else sys.argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
