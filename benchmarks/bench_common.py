"""What the single-core benchmarks share: the header line naming the command, commit and load, and the pinning."""

from __future__ import annotations

import datetime
import os
import subprocess
from pathlib import Path


def header(script: str, argv: list[str]) -> str:
    """`# $ python benchmarks/<script> <argv> | date | commit | CPUs and load average`."""
    root = Path(__file__).resolve().parents[1]
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, check=False
    ).stdout.strip()
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    return (
        f"# $ python benchmarks/{script} {' '.join(argv)}".rstrip()
        + f"  | {datetime.date.today().isoformat()} | commit {commit or 'unknown'}"
        + f" | {os.cpu_count()} CPUs, load average {load} (1/5/15 min) at start"
    )


def pin_to_one_core() -> None:
    """Run on one core, so a measurement and its floor share it alike on a shared machine."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
