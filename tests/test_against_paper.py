"""The mechanical comparison of our tables with the paper's ordering (`recipes/against_paper.py`)."""

from __future__ import annotations

import numpy as np
import pytest

from recipes import against_paper


def runs(*best: float, final: float = 0.5) -> list[dict]:
    return [{"best_val_success": b, "test": {"success_rate": final}} for b in best]


@pytest.mark.parametrize(
    ("a", "b", "verdict", "within"),
    [
        ((0.1, 0.1), (0.9, 0.9), "reversed", False),
        ((0.4, 0.6), (0.5, 0.55), "reversed", True),  # 50 ± 14.1 vs 52.5 ± 3.5 (sample std)
        ((0.0,), (0.0,), "tied", False),
        ((0.9,), (0.1,), "holds", False),  # one seed: no spread
        ((0.4, 0.8), (0.35, 0.35), "holds", True),  # 60 ± 28.3 vs 35: outside a population std (20), inside this
    ],
)
def test_a_comparison_is_judged_on_the_means_and_the_larger_sample_std(a, b, verdict, within):
    c = against_paper.compare("a", "b", runs(*a), runs(*b), 80, 20)
    assert (c.verdict, c.within_spread) == (verdict, within)
    assert c.spread == pytest.approx(
        max(np.std(a, ddof=1) if len(a) > 1 else 0, np.std(b, ddof=1) if len(b) > 1 else 0) * 100
    )


def test_a_side_not_run_gives_no_comparison():
    assert against_paper.compare("a", "b", runs(0.9), None, 80, 20) is None
    assert against_paper.pair_comparisons([("a", "b", runs(0.5), None, 1, 0)]) == []
    assert against_paper.section([]) == []


def test_the_new_cups_fail_only_when_they_fall_more_than_the_spread_below_the_training_cup():
    def cups(new: float) -> list[dict]:
        out = runs(0.8, 0.8)
        for r, final in zip(out, (0.5, 0.7)):  # the training cup: 60 ± 14.1 %
            r["test"]["success_rate"] = final
            r["test_other_cups"] = {"blue": {"success_rate": new}, "green": {"success_rate": new}}
        return out

    def verdict(new: float) -> str:
        (c,) = [c for c in against_paper.table2_comparisons({"ucmr": {"self_bc": cups(new)}}) if c.kind == "close"]
        return c.verdict

    assert verdict(0.48) == "holds"  # 12 points below: inside the sample std, not inside the population std (10)
    assert verdict(0.4) == "does not hold"


def test_table2_makes_each_of_the_paper_s_comparisons_it_has_both_sides_of():
    table = {"ucmr": {v: runs(0.5, 0.6) for v in ("self_bc", "no_self_bc", "acgd_self_bc", "gaifo_self_bc")}}
    pairs = {(c.a, c.b) for c in against_paper.table2_comparisons(table)}
    assert pairs == {("ours with Self-BC", "ours without"), ("ours with Self-BC", "ACGD with Self-BC"),
                     ("ACGD with Self-BC", "GAIfO with Self-BC")}  # fmt: skip
    table["generic"] = {"gaifo_self_bc": runs(0.1, 0.1)}
    generic = [c for c in against_paper.table2_comparisons(table) if c.b.startswith("ResNet50")]
    assert [(c.paper_b, c.verdict) for c in generic] == [(0.0, "holds")]
