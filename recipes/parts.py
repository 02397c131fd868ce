"""The parts of the policy tables: one `recipes.policy_results` experiment each (a few variants x the
seeds, on one encoder), sized to run in <= 2 h on 2 cores at CPU scale; a table is assembled from its
parts' JSON (`recipes.tables`). `dvc.yaml` declares one stage per part (`recipes.dvc_stages`).

Encoders: "ucmr" (the paper's), and "generic", what the paper calls "pretrained ResNet50": ImageNet
weights cannot be fetched here, so it is the offline stand-in of `encoder_generic_<scale>.yaml` (the
same network trained with SimSiam on the raw frames: no mixup, no audio labels); each table says so.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from data_tools.schema import DataToolsError
from recipes import policy_results


# Where the pipeline's stages write and read (recipes.dvc_stages declares them; recipes.reproduce reads them).
def work(scale: str) -> str:
    return f"outputs/reproduce/{scale}"


def dataset_dir(scale: str, task: str) -> str:
    return f"{work(scale)}/datasets/{task}"


def encoder_run(scale: str, encoder: str, task: str) -> str:
    return f"{work(scale)}/encoder_{encoder}" + ("" if task == "water" else f"_{task}")


def encoder_dir(scale: str, encoder: str, task: str) -> str:
    return f"{encoder_run(scale, encoder, task)}/encoder"


def config(kind: str, scale: str) -> str:
    return f"recipes/configs/{kind}_{scale}.yaml"


def landscape_path(results_dir: str | Path, scale: str, name: str = "water") -> Path:
    """A `recipes.reward_landscape` report on validation episodes (`ucmr-reward-landscape --out`)."""
    return Path(results_dir) / f"reward_landscape_{scale}_{name}.json"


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
    # report on validation episodes, `<results_dir>/reward_landscape_<scale>_<landscape>.json`, which its
    # dvc stage writes first on the encoder the part runs on (DVC reruns it when that encoder is rebuilt);
    # without one the policy config's threshold holds (chosen on the encoder of the committed UCMR water parts).
    landscape: str | None = None

    def landscape_report(self, results_dir: str, scale: str) -> Path | None:
        return None if self.landscape is None else landscape_path(results_dir, scale, self.landscape)

    def own_success_flags(self, results_dir: str, scale: str) -> list[str]:
        path = self.landscape_report(results_dir, scale)
        if path is None:
            return []
        if not path.exists():
            raise DataToolsError(
                f"part {self.name}: ACGD's success threshold is read from {path}, which is missing; "
                f"`dvc repro {scale}_landscape_{self.landscape}` writes it"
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


TABLE2_COLUMNS = ("self_bc", "no_self_bc", "acgd_self_bc", "acgd_no_self_bc", "gaifo_self_bc", "gaifo_no_self_bc")
TABLE2_PAPER = {"ucmr": policy_results.PAPER_BEST, "generic": dict.fromkeys(TABLE2_COLUMNS, 0.0)}
