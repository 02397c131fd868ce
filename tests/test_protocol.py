"""The seed protocol (docs/protocol.md): training, selection, monitor and report seeds never mix.

Every choice is made on selection seeds, a result's "best during training" is read on monitor seeds,
and its final policy on report seeds; the recipes refuse a seed from the wrong range, each with one
message, and a result counts how often it has looked at its report seeds."""

from __future__ import annotations

import json

import pytest

from recipes.eval_policy import EvalPolicyConfig
from recipes.policy_results import PolicyResultsConfig
from recipes.report_looks import record_report_look
from ucmr_policy.constants import (
    EVAL_SPLITS,
    MONITOR_SEEDS,
    REPORT_SEEDS,
    RETIRED_SEEDS,
    SELECTION_SEEDS,
    TRAINING_SEEDS,
)
from ucmr_policy.rl.train import TRAIN_SEED_BASE, WARMUP_SEED_BASE, PolicyTrainConfig, ValidationConfig

RANGES = (SELECTION_SEEDS, MONITOR_SEEDS, REPORT_SEEDS, RETIRED_SEEDS)


def test_the_ranges_are_disjoint_and_the_other_seed_bases_fall_in_none_of_the_evaluation_ranges():
    for i, a in enumerate(RANGES):
        for b in RANGES[i + 1 :]:
            assert a.stop <= b.start or b.stop <= a.start, (a, b)
        assert a.stop <= TRAINING_SEEDS.start  # training episodes (1,000,000 x (seed + 1) + n) lie above all
    assert TRAIN_SEED_BASE == TRAINING_SEEDS.start
    assert not any(WARMUP_SEED_BASE in r or WARMUP_SEED_BASE + 999 in r for r in RANGES)
    assert set(EVAL_SPLITS) == {"selection", "monitor", "report"}
    assert REPORT_SEEDS.holds(REPORT_SEEDS.start, 100) and not REPORT_SEEDS.holds(REPORT_SEEDS.stop - 5, 10)


def policy_config(**eval_fields) -> PolicyTrainConfig:
    return PolicyTrainConfig(encoder_path="unused", eval=ValidationConfig(**eval_fields))


@pytest.mark.parametrize("start", [SELECTION_SEEDS.start, MONITOR_SEEDS.start])
def test_a_training_run_s_validation_curve_runs_on_selection_or_monitor_seeds(start):
    assert policy_config(seed_start=start, episodes=50).eval.seed_start == start


@pytest.mark.parametrize("start", [REPORT_SEEDS.start, RETIRED_SEEDS.start, MONITOR_SEEDS.stop - 10])
def test_a_training_run_refuses_to_validate_on_report_or_retired_seeds_or_across_a_range_end(start):
    with pytest.raises(ValueError, match="report seeds are for a result's final policy only"):
        policy_config(seed_start=start, episodes=50)


def test_the_evaluation_recipe_reports_on_report_seeds_and_refuses_a_selection_or_monitor_seed_as_report():
    assert EvalPolicyConfig(rows=["random"]).seed_start == REPORT_SEEDS.start
    assert EvalPolicyConfig(rows=["random"], split="selection").seed_start == SELECTION_SEEDS.start
    for start in (SELECTION_SEEDS.start, MONITOR_SEEDS.start, RETIRED_SEEDS.start):
        with pytest.raises(ValueError, match="are not all report"):
            EvalPolicyConfig(rows=["random"], seed_start=start)
    with pytest.raises(ValueError, match="are not all monitor"):
        EvalPolicyConfig(rows=["random"], split="monitor", seed_start=REPORT_SEEDS.start)
    with pytest.raises(ValueError, match="split must be one of"):
        EvalPolicyConfig(rows=["random"], split="test")


def test_a_result_s_final_policies_play_report_seeds_and_its_runs_validate_on_monitor_seeds():
    base = dict(encoder_path="e", dataset_root="d")
    cfg = PolicyResultsConfig(**base)
    assert cfg.test_seed_start in REPORT_SEEDS and cfg.monitor_seed_start in MONITOR_SEEDS
    from recipes.policy_results import train_command

    assert f"--eval.seed_start={MONITOR_SEEDS.start}" in train_command(cfg, "self_bc", 0)
    with pytest.raises(ValueError) as error:
        PolicyResultsConfig(
            **base, test_seed_start=1000, monitor_seed_start=SELECTION_SEEDS.start,
            train_overrides=["--eval.seed_start=500000"],
        )  # fmt: skip
    message = str(error.value)  # every problem at once
    assert "are not all report" in message and "is not a monitor" in message and "monitor_seed_start, not" in message


def test_each_write_of_report_numbers_is_one_more_look_kept_beside_the_result(tmp_path):
    assert [record_report_look(tmp_path / "table2") for _ in range(3)] == [1, 2, 3]
    assert record_report_look(tmp_path / "table3") == 1
    assert json.loads((tmp_path / "report_looks.json").read_text()) == {"table2": 3, "table3": 1}
    (tmp_path / "report_looks.json").write_text('{"table2": "many"}')
    with pytest.raises(ValueError, match="expected"):
        record_report_look(tmp_path / "table2")
    assert (tmp_path / "report_looks.json").read_text() == '{"table2": "many"}'  # nothing overwritten


def test_the_committed_configs_validate_on_selection_seeds_and_no_recipe_names_a_retired_seed():
    """The training configs' curves are pilots' (selection); a result's runs move theirs to monitor."""
    from pathlib import Path

    from data_tools import cli

    root = Path(__file__).resolve().parents[1]
    for name in ("policy_cpu.yaml", "policy_paper.yaml"):
        cfg = cli.parse_config(PolicyTrainConfig, [f"--config_path={root / 'recipes/configs' / name}"])
        assert cfg.eval.seed_start in SELECTION_SEEDS, name
    for path in (root / "recipes").rglob("*.py"):
        text = path.read_text()
        assert "seed_start=1000" not in text and "seed=1000" not in text, path
