"""Table I of the paper: proxy-task accuracy on held-out episodes for three loss combinations.

    Net1  ConLoss only (SimSiam), scored by a linear probe on the frozen 512-d features
    Net2  CroMLoss only
    Net3  ConLoss, then CroMLoss (the UCMR recipe)
Each net gets the same epoch budget, as in §4.2 (Net1 200 Con, Net2 200 CroM, Net3 100 + 100).

    python recipes/table1.py --scale cpu --synthetic=true          # demo data, smoke run
    python recipes/table1.py --config_path recipes/configs/table1_cpu.yaml   # the committed cpu table
    python recipes/table1.py --scale cpu --dataset_root DATA
    python recipes/table1.py --scale paper --dataset_root DATA --seeds "[0,1,2]"

Writes results/table1_<scale>[_<tag>].json and .md. `--train.<key>=...` overrides the scale's training config
(recipes/configs/encoder_<scale>.yaml), e.g. `--train.model.image_size=96`. Each net trains into
outputs/table1/<scale>/seed<k>/net<i> and resumes there if the command is rerun.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

# Idle OpenMP threads sleep instead of spinning: on a small shared CPU box spinning threads slowed
# training steps up to 10x. Must be set before torch loads OpenMP; an explicit setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

try:
    import ucmr_policy  # noqa: F401
except ImportError:  # running from a checkout that is not pip-installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import draccus  # noqa: E402
import numpy as np  # noqa: E402
from sklearn.metrics import confusion_matrix  # noqa: E402

from ucmr_policy.audio.labels import LABEL_NAMES  # noqa: E402
from ucmr_policy.encoders.evaluate import heldout_accuracy  # noqa: E402
from ucmr_policy.encoders.mixup import PERFORMER_NAMES  # noqa: E402
from ucmr_policy.encoders.train import EncoderTrainConfig, StageConfig, Trainer, load_training_set  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PAPER = {"Net1": 16.27, "Net2": 95.41, "Net3": 98.07}  # Table I, %
PAPER_TABLE1_EPOCHS = (100, 100)  # §4.2: Net3 = 100 ConLoss + 100 CroMLoss epochs


@dataclass
class Table1Config:
    scale: str = "cpu"  # picks recipes/configs/encoder_<scale>.yaml
    con_epochs: int | None = None  # Net3's ConLoss epochs (None: the scale config's; paper scale: 100)
    crom_epochs: int | None = None  # Net3's CroMLoss epochs (None: the scale config's; paper scale: 100)
    seeds: list[int] = field(default_factory=lambda: [0])  # training seeds; the held-out split stays fixed
    synthetic: bool = False  # cartoon demo data instead of a dataset (smoke runs only)
    dataset_root: str | None = None
    dataset_repo_id: str | None = None
    output_root: str = "outputs/table1"
    results_dir: str = "results"
    tag: str | None = None  # names a variant: results/table1_<scale>_<tag>.json, outputs/table1/<scale>_<tag>


def parse(argv: list[str]) -> tuple[Table1Config, EncoderTrainConfig]:
    own = [a for a in argv if not a.startswith("--train.")]
    train_args = ["--" + a[len("--train.") :] for a in argv if a.startswith("--train.")]
    cfg = draccus.parse(Table1Config, args=own)
    base = draccus.parse(
        EncoderTrainConfig, config_path=REPO / f"recipes/configs/encoder_{cfg.scale}.yaml", args=train_args
    )
    base.dataset = dataclasses.replace(
        base.dataset, synthetic=cfg.synthetic, root=cfg.dataset_root, repo_id=cfg.dataset_repo_id
    )
    return cfg, base


def net_configs(cfg: Table1Config, base: EncoderTrainConfig, seed: int) -> dict[str, EncoderTrainConfig]:
    default = PAPER_TABLE1_EPOCHS if cfg.scale == "paper" else (base.con.epochs, base.crom.epochs)
    con = cfg.con_epochs if cfg.con_epochs is not None else default[0]
    crom = cfg.crom_epochs if cfg.crom_epochs is not None else default[1]
    plan = {"Net1": (con + crom, 0), "Net2": (0, con + crom), "Net3": (con, crom)}
    root = Path(cfg.output_root) / _name(cfg) / f"seed{seed}"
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


def _name(cfg: Table1Config) -> str:
    return cfg.scale + (f"_{cfg.tag}" if cfg.tag else "")


def _mean_std(xs: list[float]) -> tuple[float, float]:
    return float(np.mean(xs)), float(np.std(xs, ddof=1)) if len(xs) > 1 else 0.0


def write_markdown(path: Path, res: dict) -> None:
    seeds = res["seeds"]
    lines = [
        f"# Table I (proxy-task accuracy), scale `{res['scale']}`"
        + (f", variant `{res['tag']}`" if res.get("tag") else "")
        + f", data `{res['data']}`",
        "",
        f"Held-out episodes: {res.get('n_heldout_episodes', '?')} ({res['n_heldout']} frames: "
        + ", ".join(f"{k} {v}" for k, v in res.get("n_heldout_per_class", {}).items())
        + f"); majority-class rate {100 * res['chance']:.2f}%. "
        f"Seeds {seeds} ({'mean ± std' if len(seeds) > 1 else 'one seed'}). Epochs per net: "
        + ", ".join(f"{k} {v['con']}+{v['crom']}" for k, v in res["epochs"].items())
        + " (Con+CroM).",
        "",
        "| | ConLoss | CroMLoss | accuracy, mixed (%) | accuracy, unmixed (%) | paper (%) | train time (s) |",
        "|---|:-:|:-:|--:|--:|--:|--:|",
    ]
    for row in res["rows"]:
        m, s = row["acc_mixed_mean"], row["acc_mixed_std"]
        um, us = row["acc_unmixed_mean"], row["acc_unmixed_std"]
        pm = f" ± {100 * s:.2f}" if len(seeds) > 1 else ""
        pu = f" ± {100 * us:.2f}" if len(seeds) > 1 else ""
        lines.append(
            f"| {row['net']} | {'✓' if row['conloss'] else ''} | {'✓' if row['cromloss'] else ''} | "
            f"{100 * m:.2f}{pm} | {100 * um:.2f}{pu} | {PAPER[row['net']]:.2f} | "
            f"{np.mean(row['seconds']):.0f} |"
        )
    lines += [
        "",
        "Where the errors are (mixed held-out frames, mean over seeds): recall per audio class and accuracy "
        "per performer.",
        "",
        "| | " + " | ".join(f"{c} recall (%)" for c in LABEL_NAMES) + " | human (%) | robot (%) |",
        "|---|" + "--:|" * (len(LABEL_NAMES) + 2),
    ]
    for row in res["rows"]:
        conf = np.asarray(row["confusion_mixed"], dtype=float).sum(0)
        recall = 100 * np.diag(conf) / np.maximum(conf.sum(1), 1)
        perf = {k: 100 * np.mean([d[k] for d in row["acc_mixed_by_performer"] if k in d]) for k in ("human", "robot")}
        lines.append(
            f"| {row['net']} | "
            + " | ".join(f"{r:.1f}" for r in recall)
            + f" | {perf['human']:.1f} | {perf['robot']:.1f} |"
        )
    lines += [
        "",
        "Net1 is scored by a logistic-regression probe on its frozen 512-d features; Net2/Net3 by their "
        'classification module. "Mixed" = held-out frames after Task-Performer Mixup with a fixed draw of '
        'aux partners (the proxy task as trained); "unmixed" = the raw held-out frames.',
        "The paper does not say how Net1 was scored; its 16.27 % is below the majority-class rate, which "
        "fits a classification module that ConLoss never trained. Net1's untrained module here scores "
        + " / ".join(f"{100 * a:.2f}" for a in res["rows"][0]["acc_untrained_head"])
        + " % (mixed, per seed); the probe measures what its features hold.",
        f"Ordering Net1 < Net2 < Net3 holds: {res['ordering_holds']}; Net3 ≥ 98%: {res['net3_ge_98']}.",
        "",
        f"Command: `{res['command']}`",
    ]
    if res["data"] == "synthetic":
        lines.insert(
            2,
            "**Synthetic cartoon data (ucmr_policy.encoders.synthetic): a smoke test of the pipeline, "
            "not a reproduction of the paper's numbers.**\n",
        )
    path.write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    cfg, base = parse(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    t_all = time.perf_counter()
    data = load_training_set(base.dataset).validate()
    rows = {
        n: {
            "net": n,
            "conloss": n != "Net2",
            "cromloss": n != "Net1",
            "acc_mixed": [],
            "acc_unmixed": [],
            "acc_untrained_head": [],
            "confusion_mixed": [],  # per seed, rows = audio label, columns = prediction
            "acc_mixed_by_performer": [],
            "seconds": [],
        }
        for n in PAPER
    }
    epochs, held_info = {}, {}
    for seed in cfg.seeds:
        for name, net_cfg in net_configs(cfg, base, seed).items():
            epochs[name] = {"con": net_cfg.con.epochs, "crom": net_cfg.crom.epochs}
            t0 = time.perf_counter()
            trainer = Trainer(net_cfg, data)
            result = trainer.fit()
            preds = trainer.heldout_predictions(probe=name == "Net1")
            held = trainer.held_set
            metrics = heldout_accuracy(preds, held.audio_label)
            if name == "Net1":  # its classification module never trained: how the paper's 16.27 % can arise
                rows[name]["acc_untrained_head"].append(trainer.evaluate()["heldout_acc_mixed"])
            rows[name]["confusion_mixed"].append(
                confusion_matrix(held.audio_label, preds["mixed"], labels=range(len(LABEL_NAMES))).tolist()
            )
            rows[name]["acc_mixed_by_performer"].append(
                {
                    PERFORMER_NAMES[p]: float((preds["mixed"] == held.audio_label)[held.performer == p].mean())
                    for p in np.unique(held.performer)
                }
            )
            seconds = sum(h["seconds"] for h in result.history)  # training time, also across resumes
            logging.info("seed %d %s: %s (%.0f s this call)", seed, name, metrics, time.perf_counter() - t0)
            rows[name]["acc_mixed"].append(metrics["heldout_acc_mixed"])
            rows[name]["acc_unmixed"].append(metrics["heldout_acc_unmixed"])
            rows[name]["seconds"].append(seconds)
            counts = np.bincount(held.audio_label, minlength=len(LABEL_NAMES))
            held_info = {
                "n_heldout": int(len(held)),
                "n_heldout_per_class": dict(zip(LABEL_NAMES, counts.tolist(), strict=True)),
                "n_heldout_episodes": int(len(np.unique(held.episode_index))),
                "chance": float(counts.max() / len(held)),
            }
    for row in rows.values():
        row["acc_mixed_mean"], row["acc_mixed_std"] = _mean_std(row["acc_mixed"])
        row["acc_unmixed_mean"], row["acc_unmixed_std"] = _mean_std(row["acc_unmixed"])
    acc = [rows[n]["acc_mixed_mean"] for n in ("Net1", "Net2", "Net3")]
    res = {
        "scale": cfg.scale,
        "tag": cfg.tag,
        "data": "synthetic" if cfg.synthetic else (cfg.dataset_root or cfg.dataset_repo_id),
        "seeds": cfg.seeds,
        "epochs": epochs,
        **held_info,
        "rows": list(rows.values()),
        "paper": PAPER,
        "ordering_holds": bool(acc[0] < acc[1] < acc[2]),
        "net3_ge_98": bool(acc[2] >= 0.98),
        "wall_seconds_this_call": time.perf_counter() - t_all,
        "command": "python recipes/table1.py " + shlex.join(argv),
        "train_config": json.loads(json.dumps(dataclasses.asdict(base), default=str)),
    }
    out = Path(cfg.results_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"table1_{_name(cfg)}.json").write_text(json.dumps(res, indent=2))
    write_markdown(out / f"table1_{_name(cfg)}.md", res)
    print(json.dumps({r["net"]: round(100 * r["acc_mixed_mean"], 2) for r in res["rows"]}))
    return res


if __name__ == "__main__":
    main()
