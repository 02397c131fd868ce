"""Mean ± sample standard deviation as every rendered table shows it: one definition, so that no table
reports a population std beside another's sample std."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def finite(values: Iterable[float | None]) -> np.ndarray:
    return np.asarray([x for x in values if x is not None and np.isfinite(x)], float)


def mean_std(values: Iterable[float | None]) -> tuple[float, float | None]:
    """Mean and sample std (ddof = 1) of the finite values; the std is None for one value (no spread)."""
    v = finite(values)
    if not len(v):
        return float("nan"), None
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else None


def pm(values: Iterable[float | None], scale: float = 100.0, digits: int = 1) -> str:
    """The values times `scale` as "mean ± sample std"; the mean alone for one value; "n/a" for none."""
    v = finite(values) * scale
    return format_pm(*mean_std(v), digits) if len(v) else "n/a"


def format_pm(mean: float, std: float | None, digits: int = 1) -> str:
    """A (mean, sample std) as tables print it: the mean alone where there is no std (one seed)."""
    return f"{mean:.{digits}f}" if std is None else f"{mean:.{digits}f} ± {std:.{digits}f}"


def compare(first: tuple[float, float | None], second: tuple[float, float | None]) -> tuple[str, bool]:
    """How the first (mean, sample std) stands to the second: "above" / "below" / "tied" by the means, and
    whether the means are closer than the larger sample std ("within the spread": no ordering at these seeds;
    a one-seed side has no std). Every table's comparison with a paper's ordering is this one."""
    spread = max((s for s in (first[1], second[1]) if s is not None), default=0.0)
    diff = first[0] - second[0]
    return ("tied" if diff == 0 else "above" if diff > 0 else "below"), abs(diff) < spread


def seeds_label(counts: Iterable[int]) -> str:
    """What a table's ± means, with the number of seeds read from the data (one per cell, or their range)."""
    n = sorted(set(counts))
    if not n:
        return "no runs"
    if n == [1]:
        return "one seed (no ±)"
    seeds = f"{n[0]} seeds" if len(n) == 1 else f"{n[0]}–{n[-1]} seeds (by cell; a cell of one seed has no ±)"
    return f"mean ± sample std over {seeds}"
