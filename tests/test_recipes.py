"""The Table I and figures recipes run end to end on tiny synthetic data and write what they promise."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from data_tools.cli import ConfigError, parse_config

REPO = Path(__file__).resolve().parents[1]
TABLE1_CPU = str(REPO / "recipes/configs/table1_cpu.yaml")
# the figures recipe must see the data Table I trained on (same held-out episodes)
TINY_DATA = [
    "dataset.synthetic=true",
    "dataset.synthetic_cfg.image_size=32",
    "dataset.synthetic_cfg.episodes_per_performer=5",
    "dataset.synthetic_cfg.frames_per_episode=8",
    "dataset.synthetic_cfg.aux_per_performer=16",
]
TINY_TRAINING = ["model.image_size=32", "model.proj_dim=64", "model.pred_dim=16", "progress=false", "cpu=true"]
TINY = [f"--train.{a}" for a in TINY_TRAINING] + [f"--{a}" for a in TINY_DATA]


def _recipe(name: str):
    return importlib.import_module(f"recipes.{name}")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_table1_writes_all_nets_and_seeds_and_the_figures_recipe_reads_its_encoder(tmp_path):
    table1 = _recipe("table1")
    args = ["--config_path", TABLE1_CPU, "--con_epochs=1", "--crom_epochs=1", "--seeds=[0,1]", "--tag=t"]
    args += [f"--output_root={tmp_path / 'runs'}", f"--results_dir={tmp_path / 'results'}", *TINY]
    res = table1.run(parse_config(table1.Table1Config, args), args)
    saved = json.loads((tmp_path / "results/table1_cpu_t.json").read_text())
    assert saved["rows"] == res["rows"] and [r["net"] for r in saved["rows"]] == ["Net1", "Net2", "Net3"]
    for row in saved["rows"]:
        assert len(row["acc_mixed"]) == 2 and 0.0 <= row["acc_mixed_mean"] <= 1.0
    assert saved["epochs"] == {
        "Net1": {"con": 2, "crom": 0},
        "Net2": {"con": 0, "crom": 2},
        "Net3": {"con": 1, "crom": 1},
    }
    assert sum(saved["n_heldout_per_class"].values()) == saved["n_heldout"]
    md = (tmp_path / "results/table1_cpu_t.md").read_text()
    assert "Synthetic" in md and "± " in md and "ucmr-table1" in md

    figures = _recipe("encoder_figures")
    out = tmp_path / "figs"
    fig_args = [
        f"--encoder_path={tmp_path / 'runs/cpu_t/seed0/net3/encoder'}",
        *(f"--{a}" for a in TINY_DATA),
        "--resnet50_image_size=32",
        "--simple_cnn_image_size=64",
        "--max_probe_frames=40",
        "--max_tsne_frames=30",
        "--cell=48",
        f"--out_dir={out}",
    ]
    summary = figures.run(parse_config(figures.FiguresConfig, fig_args), fig_args)
    assert (out / "gradcam.png").stat().st_size > 0 and (out / "tsne.png").stat().st_size > 0
    assert set(summary["encoders"]) == {"UCMR", "ResNet50 (random init)", "simple CNN (random init)"}


def test_table1_config_file_parses_and_unknown_keys_fail(tmp_path, capsys):
    table1 = _recipe("table1")
    cfg = parse_config(table1.Table1Config, ["--config_path", TABLE1_CPU])
    assert (cfg.scale, cfg.seeds, cfg.con_epochs, cfg.crom_epochs) == ("cpu", [0, 1, 2], 8, 16)
    assert cfg.train.model.backbone == "resnet_small" and cfg.dataset.root == "outputs/datasets/cpu/water"
    cfg = parse_config(table1.Table1Config, ["--config_path", TABLE1_CPU, "--train.model.image_size=96"])
    assert (cfg.train.model.image_size, cfg.train.model.backbone) == (96, "resnet_small")  # override, rest kept
    cfg = parse_config(table1.Table1Config, ["--config_path", str(REPO / "recipes/configs/table1_paper.yaml")])
    assert (cfg.con_epochs, cfg.crom_epochs, cfg.train.model.backbone, cfg.train.model.image_size) == (
        100,
        100,
        "resnet50",
        244,
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("scale: cpu\nseed: [0]\n")
    with pytest.raises(ConfigError, match="seed"):
        parse_config(table1.Table1Config, ["--config_path", str(bad)])
    assert table1.main(["--config_path", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: Table1Config") and "seed" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("recipe", ["train_encoder", "table1", "encoder_figures"])
def test_recipe_sets_the_openmp_wait_policy_before_torch_loads(recipe):
    """OpenMP reads OMP_WAIT_POLICY when torch loads it: data_tools.cli must be imported, and set it, first."""
    code = (
        f"import os, sys; import recipes.{recipe}; order = list(sys.modules); "
        "print(os.environ['OMP_WAIT_POLICY'], order.index('data_tools.cli') < order.index('torch'))"
    )
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["PASSIVE", "True"]
