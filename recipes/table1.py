"""Table I of the paper: proxy-task accuracy on held-out episodes for three loss combinations.

    Net1  ConLoss only (SimSiam), scored by a linear probe on the frozen 512-d features
    Net2  CroMLoss only
    Net3  ConLoss, then CroMLoss (the UCMR recipe)
Each net gets the same epoch budget, as in §4.2 (Net1 200 Con, Net2 200 CroM, Net3 100 + 100).

    ucmr-table1 --config_path recipes/configs/table1_cpu.yaml   # the committed cpu table
    ucmr-table1 --config_path recipes/configs/table1_cpu.yaml --dataset.synthetic=true --tag=smoke
    ucmr-table1 --config_path recipes/configs/table1_cpu.yaml --dataset.root DATA --tag=mydata
    ucmr-table1 --config_path recipes/configs/table1_paper.yaml   # needs a GPU

The config nests the training config every net starts from (`train`, which the yaml includes from
recipes/configs/encoder_<scale>.yaml) and the frames (`dataset`, as for recipes/train_encoder.py);
`--train.<key>=...` overrides the former, e.g. `--train.model.image_size=96`. Each net replaces its
epochs, seed and output dir. Writes results/table1_<scale>[_<tag>].json and .md; each net trains
into outputs/table1/<scale>[_<tag>]/seed<k>/net<i> and resumes there if the command is rerun.
"""

from __future__ import annotations

from data_tools import cli
from data_tools.cli import run_cli

# isort: split

import dataclasses
import json
import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sklearn.metrics import confusion_matrix

from recipes import stats
from recipes.train_encoder import EncoderDataConfig
from ucmr_policy.constants import LABEL_NAMES, NUM_CLASSES, PERFORMER_NAMES, PERFORMERS
from ucmr_policy.encoders.data import EncoderTrainingSet
from ucmr_policy.encoders.evaluate import heldout_accuracy
from ucmr_policy.encoders.train import EncoderTrainConfig, StageConfig, Trainer

PAPER = {"Net1": 16.27, "Net2": 95.41, "Net3": 98.07}  # Table I, %
SCORES = ("acc_mixed", "acc_unmixed", "acc_untrained_head", "confusion_mixed", "acc_mixed_by_performer")


@dataclass
class Table1Config:
    train: EncoderTrainConfig = field(default_factory=EncoderTrainConfig)  # §4.1.1; each net sets epochs, seed, dir
    dataset: EncoderDataConfig = field(default_factory=EncoderDataConfig)
    con_epochs: int = 100  # Net3's ConLoss epochs (§4.2); Net1 trains con + crom ConLoss epochs
    crom_epochs: int = 100  # Net3's CroMLoss epochs (§4.2); Net2 trains con + crom CroMLoss epochs
    seeds: list[int] = field(default_factory=lambda: [0])  # training seeds; the held-out split stays fixed
    scale: str = "paper"  # names the results: the preset `train` holds (encoder_<scale>.yaml)
    tag: str | None = None  # names a variant: results/table1_<scale>_<tag>.json, outputs/table1/<scale>_<tag>
    output_root: str = "outputs/table1"
    results_dir: str = "results"

    @property
    def name(self) -> str:
        return self.scale + (f"_{self.tag}" if self.tag else "")


def net_configs(cfg: Table1Config, seed: int) -> dict[str, EncoderTrainConfig]:
    """Each net's training config: the same epoch budget split over the two losses."""
    con, crom, base = cfg.con_epochs, cfg.crom_epochs, cfg.train
    plan = {"Net1": (con + crom, 0), "Net2": (0, con + crom), "Net3": (con, crom)}
    root = Path(cfg.output_root) / cfg.name / f"seed{seed}"
    return {
        name: dataclasses.replace(
            base,
            seed=seed,
            output_dir=str(root / name.lower()),
            con=StageConfig(c, base.con.batch_size),
            crom=StageConfig(m, base.crom.batch_size),
        )
        for name, (c, m) in plan.items()
    }


def score_net(trainer: Trainer, name: str) -> dict:
    """One seed's held-out scores of a trained net (the values of `SCORES`)."""
    held = trainer.held_set
    preds = trainer.heldout_predictions(probe=name == "Net1")
    metrics = heldout_accuracy(preds, held.audio_label)
    correct = preds["mixed"] == held.audio_label
    scores = {
        "acc_mixed": metrics["heldout_acc_mixed"],
        "acc_unmixed": metrics["heldout_acc_unmixed"],
        # rows = audio label, columns = prediction
        "confusion_mixed": confusion_matrix(held.audio_label, preds["mixed"], labels=range(NUM_CLASSES)).tolist(),
        "acc_mixed_by_performer": {
            PERFORMER_NAMES[p]: float(correct[held.performer == p].mean()) for p in np.unique(held.performer)
        },
    }
    if name == "Net1":  # its classification module never trained: how the paper's 16.27 % can arise
        scores["acc_untrained_head"] = trainer.evaluate()["heldout_acc_mixed"]
    return scores


def heldout_summary(held: EncoderTrainingSet) -> dict:
    counts = np.bincount(held.audio_label, minlength=NUM_CLASSES)
    return {
        "n_heldout": int(len(held)),
        "n_heldout_per_class": dict(zip(LABEL_NAMES, counts.tolist(), strict=True)),
        "n_heldout_episodes": int(len(np.unique(held.episode_index))),
        "chance": float(counts.max() / len(held)),
    }


def _mean_std(xs: list[float]) -> tuple[float, float]:
    """Stored beside the per-seed scores; the table renders from the per-seed scores (`stats.pm`)."""
    mean, std = stats.mean_std(xs)
    return mean, std or 0.0


def _accuracy_table(res: dict) -> list[str]:
    rows = res["rows"]
    lines = [
        f"Held-out episodes: {res.get('n_heldout_episodes', '?')} ({res['n_heldout']} frames: "
        + ", ".join(f"{k} {v}" for k, v in res.get("n_heldout_per_class", {}).items())
        + f"); majority-class rate {100 * res['chance']:.2f}%. Accuracy: "
        f"{stats.seeds_label(len(r['acc_mixed']) for r in rows)} (training seeds {res['seeds']}). Epochs per net: "
        + ", ".join(f"{k} {v['con']}+{v['crom']}" for k, v in res["epochs"].items())
        + " (Con+CroM).",
        "",
        "| | ConLoss | CroMLoss | accuracy, mixed (%) | accuracy, unmixed (%) | paper (%) | train time (s) |",
        "|---|:-:|:-:|--:|--:|--:|--:|",
    ]
    for row in rows:
        lines.append(
            f"| {row['net']} | {'✓' if row['conloss'] else ''} | {'✓' if row['cromloss'] else ''} | "
            f"{stats.pm(row['acc_mixed'], digits=2)} | {stats.pm(row['acc_unmixed'], digits=2)} | "
            f"{PAPER[row['net']]:.2f} | {np.mean(row['seconds']):.0f} |"
        )
    return lines


def _error_table(res: dict) -> list[str]:
    """Recall per audio class and accuracy per performer, from the per-seed confusion matrices."""
    columns = [f"{c} recall (%)" for c in LABEL_NAMES] + [f"{p} (%)" for p in PERFORMERS]
    lines = [
        "Where the errors are (mixed held-out frames, mean over seeds): recall per audio class and accuracy "
        "per performer.",
        "",
        "| | " + " | ".join(columns) + " |",
        "|---|" + "--:|" * len(columns),
    ]
    for row in res["rows"]:
        conf = np.asarray(row["confusion_mixed"], dtype=float).sum(0)
        recall = 100 * np.diag(conf) / np.maximum(conf.sum(1), 1)
        perf = [100 * np.mean([d[p] for d in row["acc_mixed_by_performer"] if p in d]) for p in PERFORMERS]
        lines.append(f"| {row['net']} | " + " | ".join(f"{v:.1f}" for v in [*recall, *perf]) + " |")
    return lines


def _ordering(res: dict) -> str:
    """The paper's ordering Net1 < Net2 < Net3 on our mean mixed accuracy, and its Net3 >= 98 %."""
    acc = {row["net"]: np.mean(row["acc_mixed"]) for row in res["rows"]}
    holds = acc["Net1"] < acc["Net2"] < acc["Net3"]
    return (f"Paper's ordering Net1 < Net2 < Net3 (accuracy, mixed): {'holds' if holds else '**does not hold**'}; "
            f"Net3 ≥ 98 %: {'yes' if acc['Net3'] >= 0.98 else '**no**'}.")  # fmt: skip


def markdown(res: dict) -> str:
    """Table I of one results JSON (a pure function of it: the committed markdown is regenerated from it)."""
    title = (
        f"# Table I (proxy-task accuracy), scale `{res['scale']}`"
        + (f", variant `{res['tag']}`" if res.get("tag") else "")
        + f", data `{res['data']}`"
    )
    lines = [title, ""]
    if res["data"] == "synthetic":
        lines += [
            "**Synthetic cartoon data (ucmr_policy.testing.synthetic_encoder_data): a smoke test of the "
            "pipeline, not a reproduction of the paper's numbers.**\n"
        ]
    feature_dim = res["train_config"]["model"]["feature_dim"]
    lines += _accuracy_table(res) + [""] + _error_table(res)
    lines += [
        "",
        f"Net1 is scored by a logistic-regression probe on its frozen {feature_dim}-d features; Net2/Net3 by their "
        'classification module. "Mixed" = held-out frames after Task-Performer Mixup with a fixed draw of '
        'aux partners (the proxy task as trained); "unmixed" = the raw held-out frames.',
        "Net1's classification module, which ConLoss never trains, scored like Net2/Net3's (mixed, per seed): "
        + " / ".join(f"{100 * a:.2f}" for a in res["rows"][0]["acc_untrained_head"])
        + " %.",
        _ordering(res),
        "",
        f"Command: `{res['command']}`",
    ]
    return "\n".join(lines) + "\n"


def run(cfg: Table1Config, argv: list[str]) -> dict:
    """Train and score every net for every seed; write the json and markdown tables; return the json."""
    t_all = time.perf_counter()
    data = cfg.dataset.load().validate()
    rows = {
        n: {"net": n, "conloss": n != "Net2", "cromloss": n != "Net1"} | {k: [] for k in SCORES} | {"seconds": []}
        for n in PAPER
    }
    epochs, held_info = {}, {}
    for seed in cfg.seeds:
        for name, net_cfg in net_configs(cfg, seed).items():
            epochs[name] = {"con": net_cfg.con.epochs, "crom": net_cfg.crom.epochs}
            t0 = time.perf_counter()
            trainer = Trainer(net_cfg, data)
            result = trainer.fit()
            scores = score_net(trainer, name)
            for key, value in scores.items():
                rows[name][key].append(value)
            rows[name]["seconds"].append(sum(h["seconds"] for h in result.history))  # also across resumes
            logging.info(
                "seed %d %s: mixed %.4f, unmixed %.4f (%.0f s this call)",
                seed, name, scores["acc_mixed"], scores["acc_unmixed"], time.perf_counter() - t0,
            )  # fmt: skip
            held_info = heldout_summary(trainer.held_set)
    for row in rows.values():
        row["acc_mixed_mean"], row["acc_mixed_std"] = _mean_std(row["acc_mixed"])
        row["acc_unmixed_mean"], row["acc_unmixed_std"] = _mean_std(row["acc_unmixed"])
    acc = [rows[n]["acc_mixed_mean"] for n in ("Net1", "Net2", "Net3")]
    res = {
        "scale": cfg.scale,
        "tag": cfg.tag,
        "data": cfg.dataset.name,
        "seeds": cfg.seeds,
        "epochs": epochs,
        **held_info,
        "rows": list(rows.values()),
        "paper": PAPER,
        "ordering_holds": bool(acc[0] < acc[1] < acc[2]),
        "net3_ge_98": bool(acc[2] >= 0.98),
        "wall_seconds_this_call": time.perf_counter() - t_all,
        "command": cli.command_line("ucmr-table1", argv),
        "train_config": json.loads(json.dumps(dataclasses.asdict(cfg.train), default=str)),
    }
    res = cli.write_result(res, Path(cfg.results_dir) / f"table1_{cfg.name}", markdown)
    print(json.dumps({r["net"]: round(100 * r["acc_mixed_mean"], 2) for r in res["rows"]}))
    return res


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    return run_cli(Table1Config, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
