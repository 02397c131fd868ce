"""`recipes.fill_estimate`: the listener's fill estimate scored against the simulator's truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from recipes import fill_estimate as fe
from ucmr_policy.audio.listener import FillEstimate
from ucmr_policy.constants import NOISE, POUR_IN, POUR_OUT


def tiny(tmp_path, **overrides) -> fe.FillEstimateConfig:
    """Two held-out episodes of one quantitative target, one synthesis model."""
    settings = dict(episodes=2, tasks=["quantitative"], quantitative_fractions=[0.5], presets=["clean"],
                    pour_models=["stationary"], out=str(tmp_path / "fill"))  # fmt: skip
    return fe.FillEstimateConfig(**{**settings, **overrides})


def truth_listener(monkeypatch, offset_ml: float):
    """A fake listener that hears each window's true ml in the cup plus `offset_ml` (it peeks at the pour
    just simulated: only a test may)."""
    simulated = []
    real_simulate = fe.simulate_pour

    def simulate(*args, **kwargs):
        simulated.append(real_simulate(*args, **kwargs))
        return simulated[-1]

    monkeypatch.setattr(fe, "simulate_pour", simulate)

    def estimator(windows, sample_rate, radius_m, height_m):
        truth = simulated[-1].in_cup_ml
        assert len(windows) == len(truth)
        return FillEstimate(truth + offset_ml, np.ones_like(truth))

    return estimator


def test_a_listener_hearing_the_truth_scores_zero_and_an_offset_scores_the_offset(tmp_path, monkeypatch):
    exact = fe.run(tiny(tmp_path), [], truth_listener(monkeypatch, 0.0))
    row = exact["results"]["stationary"]["clean"]["quantitative_50"]
    assert row["n_episodes"] == 2 and row["final_error_mean_ml"] == 0 and row["final_max_abs_error_ml"] == 0
    assert row["final_within_tolerance"] == 1 and row["in_range_all_within_tolerance"]
    assert row["final_within_2_std"] == 1  # the fake states a std of 1 ml
    assert row["pour_in"]["n_windows"] > 0 and row["pour_in"]["max_abs_error_ml"] == 0
    assert exact["target_met"] == {"stationary": {"clean": True}}

    off = fe.run(tiny(tmp_path), [], truth_listener(monkeypatch, 6.0))  # past the ±5 ml tolerance
    row = off["results"]["stationary"]["clean"]["quantitative_50"]
    assert row["final_error_mean_ml"] == pytest.approx(6.0) and row["final_error_std_ml"] == pytest.approx(0.0)
    assert row["final_within_tolerance"] == 0 and not row["in_range_all_within_tolerance"]
    assert row["final_within_2_std"] == 0
    assert row["pour_in"]["within_tolerance"] == 0 and row["pour_in"]["mean_abs_error_ml"] == pytest.approx(6.0)
    assert off["target_met"] == {"stationary": {"clean": False}}


def test_the_report_of_a_tiny_run_of_the_listener(tmp_path):
    report = fe.run(tiny(tmp_path, presets=["phone", "clean"]), ["--episodes", "2"])
    stored = json.loads((tmp_path / "fill.json").read_text())
    assert (tmp_path / "fill.md").read_text() == fe.markdown(stored)  # the table is its JSON rendered
    assert stored["command"] == "ucmr-fill-estimate --episodes 2" and stored["commit"] == report["commit"]
    assert stored["seeds"] == {**stored["seeds"], "first": fe.HELD_OUT_FIRST_SEED, "count": 2}
    assert stored["cup"]["capacity_ml"] == pytest.approx(200, abs=1) and stored["tolerance_ml"] == 5.0
    for preset in ("phone", "clean"):
        row = stored["results"]["stationary"][preset]["quantitative_50"]
        assert row["target_ml"] == pytest.approx(100, abs=1) and row["n_episodes"] == 2
        for episode in row["episodes"]:
            assert episode["final_error_ml"] == pytest.approx(
                episode["estimated_final_ml"] - episode["true_final_ml"], abs=2e-3
            )
            assert episode["seed"] >= fe.HELD_OUT_FIRST_SEED and episode["success"]
            assert 90 <= episode["true_final_ml"] <= 110 and episode["final_in_fill_range"]
        mean, std = np.mean([e["final_error_ml"] for e in row["episodes"]]), None
        assert row["final_error_mean_ml"] == pytest.approx(mean, abs=2e-3)
        std = np.std([e["final_error_ml"] for e in row["episodes"]], ddof=1)
        assert row["final_error_std_ml"] == pytest.approx(std, abs=2e-3)  # sample std


def test_episode_errors_are_the_estimate_minus_the_truth_on_the_pour_in_windows():
    in_cup = np.array([0.0, 0.0, 10.0, 30.0, 50.0, 50.0])
    labels = np.array([NOISE, POUR_OUT, POUR_IN, POUR_IN, POUR_IN, NOISE])
    pour = fe.SimulatedPour(seed=7, audio=np.zeros((6, 4)), in_cup_ml=in_cup, labels=labels, success=True)
    estimate = FillEstimate(np.array([0.0, 99.0, 12.0, 27.0, 50.0, 54.0]), np.full(6, 2.0))
    scores = fe.episode_errors(pour, estimate, capacity_ml=200.0, fill_range=[0.1, 0.9], tolerance_ml=5.0)
    assert scores["final_error_ml"] == pytest.approx(4.0) and scores["true_final_ml"] == 50.0
    assert scores["pour_in_errors_ml"] == [2.0, -3.0, 0.0]  # the pour-out window's 99 ml does not count
    assert scores["pour_in_in_range_errors_ml"] == [-3.0, 0.0]  # 10 ml is under 10 % of 200 ml less 5 ml
    assert scores["final_in_fill_range"] and scores["estimated_final_std_ml"] == 2.0
    with pytest.raises(ValueError):
        fe.episode_errors(pour, FillEstimate(np.zeros(5), np.zeros(5)), 200.0, [0.1, 0.9], 5.0)


def test_the_target_counts_only_episodes_whose_final_fill_is_in_range():
    def episode(error, in_range):
        return {"final_error_ml": error, "final_in_fill_range": in_range, "success": True,
                "estimated_final_std_ml": 2.0, "pour_in_errors_ml": [], "pour_in_in_range_errors_ml": []}  # fmt: skip

    summary = fe.summarise([episode(1.0, True), episode(-3.0, True), episode(40.0, False)], tolerance_ml=5.0)
    assert summary["in_range_all_within_tolerance"] and summary["n_in_fill_range"] == 2
    assert summary["final_within_tolerance"] == pytest.approx(2 / 3, abs=1e-4)
    assert summary["final_max_abs_error_ml"] == 40 and summary["final_within_2_std"] == pytest.approx(2 / 3, abs=1e-4)
    assert summary["pour_in"] == {"n_windows": 0}
    assert not fe.summarise([episode(1.0, True), episode(-5.5, True)], 5.0)["in_range_all_within_tolerance"]


def test_bad_settings_are_refused():
    for bad in ({"presets": ["studio"]}, {"pour_models": ["waves"]}, {"episodes": 0}, {"fill_range": [0.9, 0.1]}):
        with pytest.raises(ValueError):
            fe.FillEstimateConfig(**bad)
