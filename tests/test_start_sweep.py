"""`recipes.start_sweep`: the committed sweep is what chose the env's granular start, and its rule."""

from __future__ import annotations

import json
from pathlib import Path

from recipes import start_sweep
from ucmr_policy.envs.pouring_env import PouringConfig
from ucmr_policy.envs.specs import MATERIALS

RESULTS = Path(__file__).resolve().parents[1] / "results"


def test_the_most_successes_win_and_a_tie_goes_to_the_offset_nearest_the_reference():
    rows = [{"offset_m": [-0.03, 0.0, 0.1], "successes": 5}, {"offset_m": [-0.09, 0.0, 0.1], "successes": 5},
            {"offset_m": [0.0, 0.0, 0.1], "successes": 2}]  # fmt: skip
    assert start_sweep.best_offset(rows, [-0.12, 0.0, 0.1]) == [-0.09, 0.0, 0.1]
    rows[0]["successes"] = 6
    assert start_sweep.best_offset(rows, [-0.12, 0.0, 0.1]) == [-0.03, 0.0, 0.1]


def test_the_env_starts_sand_where_the_committed_sweep_found_the_most_successes():
    """Fails when PouringConfig's granular start moves without the sweep being rerun (or the other way)."""
    report = json.loads((RESULTS / "start_sweep_cpu.json").read_text())
    offset, tilt = PouringConfig().macro_start(MATERIALS["sand"])
    assert report["best_offset_m"] == report["configured_offset_m"] == list(offset)
    assert report["start_tilt_deg"] == tilt
    assert start_sweep.markdown(report) == (RESULTS / "start_sweep_cpu.md").read_text()
