"""Our Tables II-IV and Fig. 9 against the paper's orderings, mechanically: each comparison the paper's table
makes (a above b in its best-success column) judged on the runs the table shows. It *holds* when a's mean is
above b's, is *reversed* below, *tied* equal, and *within the spread* when the two means are closer than the
larger of their sample stds over seeds. Why one differs is read by people, in docs/results.md."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from recipes import stats
from recipes.policy_results import PAPER_BEST, PAPER_GENERALIZATION

BEST, FINAL, NEW_CUPS = "best_val_success", "final", "new_cups"
MEASURE_LABELS = {BEST: "best", FINAL: "final", NEW_CUPS: "final, new cups vs training cup"}
LEGEND = ("Each line is a comparison the paper's table makes (its best-success column): holds / reversed / tied "
          'on our means; "within the spread": the means are closer than the larger sample std over seeds.')  # fmt: skip


def new_cups_success(run: dict) -> float:
    """A run's final success on the cups training never showed, averaged over them (the paper's generalization)."""
    return float(np.mean([v["success_rate"] for v in run["test_other_cups"].values()]))


def values(runs: list[dict], measure: str) -> np.ndarray:
    """Each run's `measure` in %."""
    if measure == FINAL:
        return np.array([r["test"]["success_rate"] for r in runs], float) * 100
    if measure == NEW_CUPS:
        return np.array([new_cups_success(r) for r in runs]) * 100
    return np.array([r[measure] for r in runs], float) * 100


@dataclass(frozen=True)
class Comparison:
    a: str
    b: str
    paper_a: float
    paper_b: float
    ours_a: tuple[float, ...]  # each run's value, %
    ours_b: tuple[float, ...]
    measure: str = BEST
    kind: str = "above"  # "above": a's mean above b's; "close": a's mean at most the spread below b's

    @property
    def spread(self) -> float:
        return max(stats.mean_std(self.ours_a)[1] or 0.0, stats.mean_std(self.ours_b)[1] or 0.0)

    def _compared(self) -> tuple[str, bool]:
        return stats.compare(stats.mean_std(self.ours_a), stats.mean_std(self.ours_b))

    @property
    def verdict(self) -> str:
        direction, within = self._compared()
        if self.kind == "close":
            return "holds" if direction != "below" or within else "does not hold"
        return {"tied": "tied", "above": "holds", "below": "reversed"}[direction]

    @property
    def holds(self) -> bool:
        return self.verdict == "holds"

    @property
    def within_spread(self) -> bool:
        return self.kind == "above" and self._compared()[1]

    def line(self) -> str:
        verdict = self.verdict if self.holds else f"**{self.verdict}**"
        verdict += " (within the spread)" if self.within_spread else ""
        here = f"{stats.pm(self.ours_a, 1)} vs {stats.pm(self.ours_b, 1)}"
        seeds = f"{len(self.ours_a)} vs {len(self.ours_b)} seeds"
        relation = "above" if self.kind == "above" else "close to"
        return (f"- {self.a} {relation} {self.b}: paper {self.paper_a} vs {self.paper_b}; here {here} "
                f"({MEASURE_LABELS[self.measure]}, {seeds}): {verdict}")  # fmt: skip


def compare(a, b, runs_a, runs_b, paper_a, paper_b, measure=BEST, measure_b=None, kind="above") -> Comparison | None:
    """None when either side has not run (no line)."""
    if not runs_a or not runs_b:
        return None
    va, vb = values(runs_a, measure), values(runs_b, measure_b or measure)
    return Comparison(a, b, paper_a, paper_b, tuple(va.tolist()), tuple(vb.tolist()), measure, kind)


METHOD_PREFIXES = {"ours": "", "ACGD": "acgd_", "GAIfO": "gaifo_"}  # a method's Table II variants: <prefix>self_bc


def table2_comparisons(runs: dict[str, dict[str, list[dict]]]) -> list[Comparison]:
    """`runs`: encoder row -> variant -> runs, as Table II reads them."""
    u, g, p = runs.get("ucmr", {}), runs.get("generic", {}), PAPER_BEST
    out = [compare(f"{m} with Self-BC", f"{m} without", u.get(f"{x}self_bc"), u.get(f"{x}no_self_bc"),
                   p[f"{x}self_bc"], p[f"{x}no_self_bc"]) for m, x in METHOD_PREFIXES.items()]  # fmt: skip
    for suffix, words in (("self_bc", "with Self-BC"), ("no_self_bc", "without Self-BC")):
        ours, acgd, gaifo = u.get(suffix), u.get(f"acgd_{suffix}"), u.get(f"gaifo_{suffix}")
        out += [
            compare(f"ours {words}", f"ACGD {words}", ours, acgd, p[suffix], p[f"acgd_{suffix}"]),
            compare(f"ACGD {words}", f"GAIfO {words}", acgd, gaifo, p[f"acgd_{suffix}"], p[f"gaifo_{suffix}"]),
        ]
        for method, prefix in METHOD_PREFIXES.items():
            v = f"{prefix}{suffix}"
            out.append(compare(f"UCMR encoder, {method} {words}", f"ResNet50 stand-in, {method} {words}",
                               u.get(v), g.get(v), p[v], 0.0))  # fmt: skip
    ours = u.get("self_bc")
    if ours and all("test_other_cups" in r for r in ours):  # the paper: new cups cost little
        out.append(compare("the two new cups (ours with Self-BC)", "the training cup", ours, ours,
                           PAPER_GENERALIZATION["self_bc"], p["self_bc"], NEW_CUPS, FINAL, kind="close"))  # fmt: skip
    return [c for c in out if c is not None]


def table3_comparisons(ours: list[dict] | None, single: dict) -> list[Comparison]:
    p = PAPER_BEST
    out = [compare("multimodal", f"{m} only", ours, single.get(f"{m}_reward_self_bc"), p["self_bc"],
                   p[f"{m}_reward_self_bc"]) for m in ("image", "audio")]  # fmt: skip
    return [c for c in out if c is not None]


def pair_comparisons(pairs: list[tuple[str, str, list[dict] | None, list[dict] | None, float, float]]):
    """Plain pairs (Table IV, Fig. 9): (a, b, a's runs, b's runs, paper a, paper b)."""
    return [c for c in (compare(*pair) for pair in pairs) if c is not None]


def section(comparisons: list[Comparison]) -> list[str]:
    if not comparisons:
        return []
    return ["", "## Against the paper's ordering", "", LEGEND, "", *[c.line() for c in comparisons]]
