"""What the benchmarks share: the header line naming the command, commit and load, the pinning to one
core, the timer, and the verdict against targets."""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import time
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


def timed(fn, device=None) -> float:
    """Seconds `fn()` takes; on a CUDA device the queue is drained on both sides, so the GPU's work counts."""
    cuda = device is not None and device.type == "cuda"
    if cuda:
        import torch

        torch.cuda.synchronize()
    t0 = time.perf_counter()
    fn()
    if cuda:
        torch.cuda.synchronize()
    return time.perf_counter() - t0


def judge(result: dict, values: dict, targets: dict, prefix: str = "") -> None:
    """`result["meets_targets"]` and `result["targets"]` for `values` against {key: ("<=" | ">=", bound)}."""
    met = {key: values[key] <= bound if op == "<=" else values[key] >= bound for key, (op, bound) in targets.items()}
    result["meets_targets"] = all(met.values())
    result["targets"] = {f"{prefix}{key}": f"{op} {bound:g}" for key, (op, bound) in targets.items()}


def record_machine(result: dict) -> None:
    """The load at the end (other processes share the machine) and what ran: for a pinned benchmark."""
    result["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    result["machine"] = (
        f"{platform.processor() or platform.machine()}, 1 core pinned, MUJOCO_GL={os.environ['MUJOCO_GL']}"
    )
