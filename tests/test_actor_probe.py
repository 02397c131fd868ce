"""The actor-input probe (`ucmr-actor-probe`): which observations it probes for "has poured", where
each input set's columns sit, and a tiny run end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from recipes import actor_probe
from ucmr_policy.constants import EPISODE_MACRO_STEPS
from ucmr_policy.encoders import make_encoder


def _frames(tilt, poured, step=None):
    n = len(tilt)
    return {"tilt": np.asarray(tilt, float), "poured": np.asarray(poured, float),
            "step": np.arange(n) % 11 if step is None else np.asarray(step),
            "features": np.arange(n * 3, dtype=float).reshape(n, 3), "state": -np.ones((n, 2))}  # fmt: skip


def test_has_poured_is_probed_only_at_tilts_seen_both_before_and_after_a_pour():
    # 40 deg: 5 dry and 5 poured (kept); 50 deg: 9 poured and 1 dry (exactly the 10 % share: kept);
    # 60 deg: all poured (dropped); 70 deg: 19 dry and 1 poured (5 %, dropped)
    tilt = [40] * 10 + [50] * 10 + [60] * 5 + [70] * 20
    poured = [0] * 5 + [9] * 5 + [9] * 9 + [0] + [9] * 5 + [0] * 19 + [9]
    keep = actor_probe.poured_subset(_frames(tilt, poured), tilt_step_deg=10.0)
    assert keep.tolist() == [True] * 20 + [False] * 25


def test_each_input_set_holds_its_own_columns():
    frames = _frames([0, 10, 20], [0, 0, 5], step=[0, 5, 10])
    assert actor_probe.inputs_of(frames, "features").shape == (3, 3)
    both = actor_probe.inputs_of(frames, "features+clock+state")
    np.testing.assert_array_equal(both[:, 3], [0.0, 0.5, 1.0])  # the clock: step / episode length
    np.testing.assert_array_equal(both[:, 4:], -1.0)
    np.testing.assert_array_equal(actor_probe.inputs_of(frames, "clock+state")[:, 0], both[:, 3])


def test_bad_probe_configs_are_refused_with_every_problem():
    with pytest.raises(Exception, match="encoder_path is required.*folds must be >= 2"):
        actor_probe.ActorProbeConfig(episodes=3, folds=1)


def test_a_tiny_probe_run_writes_its_table(tmp_path, one_torch_thread):
    torch.manual_seed(0)
    enc = make_encoder("ucmr", backbone="resnet_small", image_size=32, feature_dim=16, proj_dim=16, pred_dim=8)
    enc.save_pretrained(tmp_path / "encoder")
    cfg = actor_probe.ActorProbeConfig(
        encoder_path=str(tmp_path / "encoder"), episodes=8, folds=2, out=str(tmp_path / "probe"),
        train_overrides=["--env.image_size=32", "--env.num_envs=4"],
    )  # fmt: skip
    summary = actor_probe.run(cfg, [])
    assert json.loads((tmp_path / "probe.json").read_text())["frames"] == summary["frames"]
    assert 8 < summary["frames"] <= 8 * (EPISODE_MACRO_STEPS + 1)
    # the step is the clock's column times the episode length: a linear probe on the clock reads it exactly
    assert summary["probes"]["clock+state"]["step_r2"] > 0.999
    assert "| features+clock+state |" in (tmp_path / "probe.md").read_text()
