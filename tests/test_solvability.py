"""`recipes.solvability`: the beam search finds a success where one exists and reports where none does."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from recipes import solvability

RESULTS = Path(__file__).resolve().parents[1] / "results"


class ToyPour:
    """Four steps; action 1 pours 30 ml into the cup, action 2 spills 10 ml, action 0 does nothing.
    Success: >= 60 ml in the cup with <= 5 ml spilled, judged at the last step only."""

    def __init__(self, spill_first: bool = False):
        self.action_space = SimpleNamespace(n=3)
        self.task = SimpleNamespace(quantitative=False, spill_tolerance_ml=5.0)
        self.target_ml, self.spill_first = 60.0, spill_first

    def reset(self, seed=None):
        self.t, self.in_cup, self.spilled = 0, 0.0, 0.0
        self.tool_pos, self.tool_tilt = np.zeros(3), 0.0

    def snapshot(self):
        return (self.t, self.in_cup, self.spilled)

    def restore(self, snap):
        self.t, self.in_cup, self.spilled = snap

    def step(self, action):
        self.t += 1
        if self.spill_first and self.t == 1:
            self.spilled += 10.0  # the first drops always land on the table
        self.in_cup += 30.0 * (action == 1)
        self.spilled += 10.0 * (action == 2)
        self.tool_tilt = float(self.t)  # a state key per step
        done = self.t == 4
        success = done and self.in_cup >= self.target_ml and self.spilled <= 5.0
        return None, 0.0, False, done, {"in_target_ml": self.in_cup, "spilled_ml": self.spilled, "is_success": success}


def test_the_beam_search_finds_a_success_and_the_most_in_the_cup_within_the_spill_tolerance():
    found = solvability.beam_search(ToyPour(), seed=0, width=2, spill_penalty=4.0)
    assert found["success"]["actions"] == [1, 1, 1, 1] and found["success"]["in_target_ml"] == 120.0
    assert found["most_in_cup_within_spill_tolerance"]["in_target_ml"] == 120.0
    none = solvability.beam_search(ToyPour(spill_first=True), seed=0, width=3, spill_penalty=4.0)
    assert none["success"] is None and none["most_in_cup_within_spill_tolerance"]["in_target_ml"] == 0.0


def test_bad_settings_are_named_in_one_error():
    with pytest.raises(ValueError, match=r"unknown task\(s\) \['honey'\].*width must be >= 1.*spill_penalty"):
        solvability.SolvabilityConfig(tasks=["honey"], width=0, spill_penalty=-1.0)
    with pytest.raises(ValueError, match=r"quantitative task alone.*\['water', 'quantitative'\].*in \(0, 1\], got 1.5"):
        solvability.SolvabilityConfig(tasks=["water", "quantitative"], target_fraction=1.5)


def test_a_target_fraction_searches_the_quantitative_task_at_that_target(tmp_path, monkeypatch):
    targets = []

    def search(env, seed, width, spill_penalty):  # the env the search would run on, not the search
        targets.append(env.target_ml)
        clean = {"in_target_ml": 0.0}
        return {"seed": seed, "success": None, "found_by": None, "most_in_cup_within_spill_tolerance": clean}

    monkeypatch.setattr(solvability, "search", search)
    out = tmp_path / "solvability_cpu_quantitative_10"
    cfg = solvability.SolvabilityConfig(tasks=["quantitative"], seeds=[0, 1], target_fraction=0.1, out=str(out))
    report = solvability.run(cfg, [])
    assert targets == [20.0, 20.0] and report["tasks"]["quantitative"]["target_ml"] == 20.0
    assert json.loads(out.with_suffix(".json").read_text())["tasks"]["quantitative"]["target_ml"] == 20.0


@pytest.mark.parametrize("path", sorted(RESULTS.glob("solvability_*.json")), ids=lambda p: p.stem)
def test_each_committed_report_is_its_json_rendered(path):
    assert solvability.markdown(json.loads(path.read_text())) == path.with_suffix(".md").read_text()
