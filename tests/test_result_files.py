"""The renderers' numbers are the data's: sample std (ddof = 1) over the seeds the data has, the appendix's
orderings checked cell by cell (that each committed table is its JSON rendered: tests/test_tables.py)."""

import json
from pathlib import Path

import pytest

from recipes import ec2_fewshot, pilot_table, pipeline

RESULTS = Path(__file__).resolve().parents[1] / "results"

EC2_RESULTS = sorted([*RESULTS.glob("ec2_*.json"), *RESULTS.glob("ec2_*/ec2_*.json")])


@pytest.mark.parametrize("path", EC2_RESULTS, ids=lambda p: str(p.relative_to(RESULTS)))
def test_a_committed_ec2_summary_is_its_runs_summarised(path):
    """The table's cells (`summary`) are the runs' sample mean and std, and an ablation's cells beside it are its
    own JSON's."""
    results = json.loads(path.read_text())
    assert results["summary"] == json.loads(json.dumps(ec2_fewshot.summarize(results["runs"])))
    for ab in results["ablations"]:
        if not ab.get("missing"):
            assert ab["summary"] == json.loads((RESULTS.parent / ab["path"]).read_text())["summary"]


def run(rep: str, best: float, seed: int, instruction: str = "language", demos: int = 10) -> dict:
    return {"task": "drawer", "demos": demos, "instruction": instruction, "representation": rep, "seed": seed,
            "best": best, "final": best / 2, "wall_s": 1.0}  # fmt: skip


def ec2_results(runs: list[dict]) -> dict:
    return {"command": "ucmr-ec2", "config": {"scale": "cpu", "results_dir": "results", "eval_episodes": 10},
            "wall_s_this_call": 1.0, "pretrain_wall_s": {}, "summary": ec2_fewshot.summarize(runs), "runs": runs,
            "appendix_table": {"10|language": {"ec2": 48.4, "r3m": 41.8},
                               "10|video": {"ec2": 53.6, "r3m": 45.7}}}  # fmt: skip


def test_ec2_cells_are_the_mean_and_sample_std_over_the_seeds_the_data_has():
    """Best 20, 50, 80 %: mean 50, sample std 30 (the population std would be 24.5); one seed: no std."""
    runs = [run("ec2", b, s) for s, b in enumerate((0.2, 0.5, 0.8))] + [run("r3m", 0.4, 0)]
    summary = ec2_fewshot.summarize(runs)
    assert summary["drawer|10|language|ec2"]["best"] == pytest.approx([50.0, 30.0])
    assert summary["drawer|10|language|ec2"]["final"] == pytest.approx([25.0, 15.0])
    assert summary["drawer|10|language|ec2"]["seeds"] == 3
    assert summary["drawer|10|language|r3m"]["best"] == [pytest.approx(40.0), None]
    table = ec2_fewshot.markdown(ec2_results(runs))
    assert "| drawer | 10 | language | 50.0 ± 30.0 (25.0) | 40.0 (20.0) | 48.4 / 41.8 |" in table
    three = ec2_fewshot.markdown(ec2_results([run("ec2", b, s) for s, b in enumerate((0.2, 0.5, 0.8))]))
    assert "mean ± sample std over 3 seeds" in three


def test_ec2_orderings_are_checked_against_the_larger_sample_std():
    """EC² above R3M (the appendix's order) holds by more than the spread, is reversed by more, or is within."""

    def verdicts(ec2: tuple[float, ...], r3m: tuple[float, ...]) -> dict:
        runs = [run("ec2", b, s, i) for i in ("language", "video") for s, b in enumerate(ec2)]
        runs += [run("r3m", b, s, i) for i in ("language", "video") for s, b in enumerate(r3m)]
        return {(r["ordering"], r["instruction"]): r["verdict"] for r in ec2_fewshot.appendix_orderings(
            ec2_results(runs))}  # fmt: skip

    # ec2 80 ± 10, r3m 50 ± 10: 30 points apart, more than the spread
    assert verdicts((0.7, 0.8, 0.9), (0.4, 0.5, 0.6))[("ec2 above r3m", "language")] == "holds"
    assert verdicts((0.4, 0.5, 0.6), (0.7, 0.8, 0.9))[("ec2 above r3m", "video")] == "reversed"
    # 9 points apart against a sample std of 10 (the population std, 8.2, would call it an ordering)
    close = verdicts((0.5, 0.6, 0.7), (0.41, 0.51, 0.61))
    assert close[("ec2 above r3m", "language")] == "within the spread"
    # the instruction ordering: video = language here, for both methods
    assert close[("ec2: video above language", "-")] == close[("r3m: video above language", "-")] == "within the spread"
    assert ec2_fewshot.order([50.0, None], [40.0, None]) == "above"  # one seed each: no spread


def test_an_ec2_ablation_is_compared_by_the_standard_error_of_sample_stds():
    """Two cells, 3 seeds each, std 30 on both sides: variance 4 x 900 / 3, standard error sqrt(1200) / 2."""
    cell = {"best": [40.0, 30.0], "final": [0, 0], "seeds": 3}
    summary = {"a|10|language|ec2": cell, "b|10|language|ec2": cell, "a|10|language|r3m": cell | {"best": [50.0, 1]}}
    ablated = {"changed": {"ec2_history": 1}, "summary": {k: cell | {"best": [70.0, 30.0]} for k in list(summary)[:2]}}
    effect = ec2_fewshot.ablation_effect(summary, ablated)
    assert effect["cells"] == 2 and effect["here"] == 40.0 and effect["there"] == 70.0
    assert effect["se"] == pytest.approx(1200**0.5 / 2)
    assert (effect["above_r3m"], effect["vs_r3m"]) == (1, 1)


def test_the_pipeline_table_is_its_rates_and_stage_times():
    result = {"command": "ucmr-pipeline", "scale": "cpu", "timings": {"collect_s": 2.5, "total_s": 2.5},
              "encoder_heldout_acc": 0.9, "policy_success_rate": 0.65, "random_success_rate": 0.0}  # fmt: skip
    table = pipeline.markdown(result)
    assert "| policy | 65.0 % |" in table and "| random | 0.0 % |" in table
    assert "90.0 %" in table and "| collect | 2.5 |" in table


def test_the_pilot_table_puts_each_validation_point_in_its_column():
    summary = {"command": "c", "varied": ["seed"], "pilots": [
        {"run": "a", "settings": {"seed": 1}, "validation_success": [[100, 0.5], [200, 0.25]], "final_entropy": 0.5},
        {"run": "b", "settings": {"seed": 2}, "validation_success": [[200, 1.0]], "final_entropy": None}]}  # fmt: skip
    table = pilot_table.markdown(summary)
    assert "| a | 1 | 50 % | 25 % | 0.50 |" in table and "| b | 2 |  | 100 % |  |" in table
