"""Do today's scenes tell good representations from bad? Linear probes on default vs varied scenes.

    ucmr-collect --config_path recipes/configs/data_cpu.yaml --tasks '[water]' --scene train \
        --root outputs/datasets/cpu_scene_train
    ucmr-train-encoder --config_path recipes/configs/encoder_cpu.yaml \
        --dataset.root outputs/datasets/cpu_scene_train/water --output_dir outputs/encoder_cpu_scene_train
    ucmr-scene-probe --encoder_path outputs/encoder_cpu/encoder \
        --default_root outputs/datasets/cpu/water --varied_root outputs/datasets/cpu_scene_train/water \
        --varied_encoder_path outputs/encoder_cpu_scene_train/encoder

Table I's caveat: a linear probe on *random* ResNet50 features scored ~94 % on the default scene's
frames, as high as UCMR, so the default scene cannot separate good representations from bad. This
runs `recipes/encoder_figures.py` (audio-class and performer probes on frozen features, fitted on
training episodes, scored on held-out ones) on a default-scene dataset and on one collected with
`--scene train` (lighting, colours and camera drawn per episode), for the given UCMR encoder and
the random-init ResNet50 and simple CNN, and writes `<out>.json` and `<out>.md` side by side.
A figures folder that already holds its figures.json is reused.
"""

from __future__ import annotations

from data_tools import cli
from data_tools.cli import run_cli

# isort: split

import json
import sys
from dataclasses import dataclass
from pathlib import Path


@dataclass
class SceneProbeConfig:
    encoder_path: str | None = None
    default_root: str | None = None  # a dataset of the default scene
    varied_root: str | None = None  # the same collection config with --scene train
    varied_encoder_path: str | None = None  # optional: a UCMR encoder trained on the varied collection
    figures_dir: str = "results/figures"
    tag: str = "encoder_cpu_water"
    out: str = "results/scene_probe_cpu_water"

    def __post_init__(self) -> None:
        missing = [n for n in ("encoder_path", "default_root", "varied_root") if not getattr(self, n)]
        if missing:
            raise ValueError(f"--{', --'.join(missing)} required")


def figures(cfg: SceneProbeConfig, root: str, name: str, encoder_path: str | None = None) -> dict:
    from recipes import encoder_figures

    out_dir = Path(cfg.figures_dir) / name
    if not (out_dir / "figures.json").exists():
        encoder = encoder_path or cfg.encoder_path
        argv = [f"--encoder_path={encoder}", f"--dataset.root={root}", f"--out_dir={out_dir}"]
        encoder_figures.main(argv)
    return json.loads((out_dir / "figures.json").read_text())


def markdown(summary: dict) -> str:
    names = list(next(iter(summary["scenes"].values()))["encoders"])
    lines = [
        "# Linear probes on frozen features: default vs varied scenes (water, CPU scale)",
        "",
        f"`{summary['command']}`",
        "",
        "Held-out-episode accuracy of a logistic-regression probe for the audio class (and, in brackets, the",
        "balanced accuracy of one for the performer: 50 % = the features do not tell who performs). The UCMR",
        "encoder was trained on the default scene only, except in the row that says otherwise; the ResNet50",
        "and the simple CNN are random init (the same weights in every row).",
        "",
        "| scene | " + " | ".join(names) + " |",
        "|---|" + "--:|" * len(names),
    ]
    for scene, data in summary["scenes"].items():
        cells = [
            f"{100 * e['probe_heldout_acc_unmixed']:.1f} ({100 * e['performer_probe_heldout_balanced_acc']:.0f})"
            for e in data["encoders"].values()
        ]
        lines.append(f"| {scene} | " + " | ".join(cells) + " |")
    lines += ["", "From:", "", *[f"- `{d['command']}`" for d in summary["scenes"].values()]]
    return "\n".join(lines) + "\n"


def run(cfg: SceneProbeConfig, argv: list[str]) -> dict:
    scenes = {
        "default": figures(cfg, cfg.default_root, cfg.tag),
        "varied (--scene train)": figures(cfg, cfg.varied_root, f"{cfg.tag}_on_scene_train"),
    }
    if cfg.varied_encoder_path:
        scenes["varied, UCMR trained on varied scenes"] = figures(
            cfg, cfg.varied_root, f"{cfg.tag}_scene_train", encoder_path=cfg.varied_encoder_path
        )
    summary = cli.write_result(
        {"command": cli.command_line("ucmr-scene-probe", argv), "scenes": scenes}, cfg.out, markdown
    )
    print(markdown(summary))
    return summary


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    return run_cli(SceneProbeConfig, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
