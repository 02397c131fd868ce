"""The Table I and figures recipes run end to end on tiny synthetic data and write what they promise."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# the figures recipe must see the data Table I trained on (same held-out episodes)
TINY_DATA = [
    "dataset.synthetic_cfg.image_size=32",
    "dataset.synthetic_cfg.episodes_per_performer=5",
    "dataset.synthetic_cfg.frames_per_episode=8",
    "dataset.synthetic_cfg.aux_per_performer=16",
]
TINY_TRAINING = ["model.image_size=32", "model.proj_dim=64", "model.pred_dim=16", "progress=false", "cpu=true"]
TINY = [f"--train.{a}" for a in TINY_TRAINING + TINY_DATA]


def _recipe(name: str):
    spec = importlib.util.spec_from_file_location(f"recipes_{name}", REPO / "recipes" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve string annotations through sys.modules
    spec.loader.exec_module(module)
    return module


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_table1_writes_all_nets_and_seeds_and_the_figures_recipe_reads_its_encoder(tmp_path):
    table1 = _recipe("table1")
    args = ["--synthetic=true", "--con_epochs=1", "--crom_epochs=1", "--seeds=[0,1]", "--tag=t"]
    args += [f"--output_root={tmp_path / 'runs'}", f"--results_dir={tmp_path / 'results'}", *TINY]
    res = table1.main(args)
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
    assert "Synthetic" in md and "± " in md and "python recipes/table1.py" in md

    figures = _recipe("encoder_figures")
    out = tmp_path / "figs"
    fig_args = [
        f"--encoder_path={tmp_path / 'runs/cpu_t/seed0/net3/encoder'}",
        "--dataset.synthetic=true",
        *(f"--{a}" for a in TINY_DATA),
        "--resnet50_image_size=32",
        "--simple_cnn_image_size=64",
        "--max_probe_frames=40",
        "--max_tsne_frames=30",
        "--cell=48",
        f"--out_dir={out}",
    ]
    summary = figures.main(fig_args)
    assert (out / "gradcam.png").stat().st_size > 0 and (out / "tsne.png").stat().st_size > 0
    assert set(summary["encoders"]) == {"UCMR", "ResNet50 (random init)", "simple CNN (random init)"}


def test_table1_config_file_parses_and_unknown_keys_fail(tmp_path):
    table1 = _recipe("table1")
    cfg, base = table1.parse(["--config_path", str(REPO / "recipes/configs/table1_cpu.yaml")])
    assert (cfg.scale, cfg.seeds, cfg.con_epochs, cfg.crom_epochs) == ("cpu", [0, 1, 2], 8, 16)
    assert base.model.backbone == "resnet_small" and base.dataset.root == cfg.dataset_root
    cfg, base = table1.parse(["--config_path", str(REPO / "recipes/configs/table1_paper.yaml")])
    assert (cfg.con_epochs, cfg.crom_epochs, base.model.backbone, base.model.image_size) == (100, 100, "resnet50", 244)
    bad = tmp_path / "bad.yaml"
    bad.write_text("scale: cpu\nseed: [0]\n")
    with pytest.raises(Exception, match="seed"):
        table1.parse(["--config_path", str(bad)])
