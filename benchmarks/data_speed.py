"""Data throughput: collection, training-style reading, and the bare decode floor, in one run.

    python benchmarks/data_speed.py                 # CPU-sized defaults, ~2 minutes on 2 cores
    python benchmarks/data_speed.py --demos 6 --image-size 96 --num-workers 4

1. collect: `collect_task` on a fresh temp dataset (simulation + formants + journal + LeRobot writes
   + labeler fit); frames/s over the whole call, plus the simulation-only share measured separately.
   One run each (a collection needs a fresh dataset, so it is not repeated).
2. read: `LeRobotDataset` + torch `DataLoader` (shuffled, batch 32) over every frame: what a trainer
   sees, video decoded per item.
3. floor: the same frames read the cheapest way we have (each video file decoded once in order with
   PyAV, the numeric columns read straight from parquet).
   Read and floor are timed in `--blocks` interleaved blocks (read, floor, floor, read, ...), so load
   from other processes hits both alike; each is the median of its blocks, and
   read_overhead_ratio = median floor fps / median read fps.
4. formants: ms per window at the default sample rate, batched and one at a time, the median of
   `--blocks` repeats (the issue's budget is <= 2 ms).

The last line is JSON with collect_fps, read_fps, read_overhead_ratio (and the rest).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # runnable from a plain checkout

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402

from ucmr_policy.constants import DEFAULT_SAMPLE_RATE, HUMAN, PERFORMER_NAMES, window_samples  # noqa: E402


def bench_collect(root: Path, args) -> dict:
    from data_tools.collect import CollectConfig, collect_task, make_plan, run_episode

    cfg = CollectConfig(
        tasks=[args.task],
        root=str(root),
        demos=args.demos,
        explore_episodes=args.explore,
        explore_steps=50,
        aux_episodes=1,
        aux_steps=50,
        image_size=args.image_size,
        video=not args.png,
        progress=False,
        background_write=args.background_write == "on",
    )
    t0 = time.perf_counter()
    report = collect_task(cfg, args.task)
    wall = time.perf_counter() - t0
    frames = report["finalize"]["frames"]
    # Simulation alone (same plan, no writing), to show where collection time goes.
    import ucmr_policy  # noqa: F401
    from ucmr_policy.envs.pouring_env import PouringEnv

    env = PouringEnv(
        task=args.task,
        performer=PERFORMER_NAMES[HUMAN],
        cup=cfg.cup,
        image_size=args.image_size,
        action_mode="continuous",
        sample_rate=cfg.sample_rate,
        max_episode_steps=max(cfg.max_demo_steps, cfg.explore_steps, cfg.aux_steps),
    )
    t0 = time.perf_counter()
    sim_frames = sum(len(run_episode(env, spec)[0]) for spec in make_plan(cfg, args.task))
    sim_s = time.perf_counter() - t0
    env.close()
    return {
        "collect_fps": frames / wall,
        "collect_frames": frames,
        "collect_s": wall,
        "sim_only_fps": sim_frames / sim_s,
        "root": report["root"],
    }


def time_read(root: str, args) -> tuple[int, float]:
    """One pass of `--read-epochs` over the dataset through LeRobotDataset + DataLoader: (frames, s)."""
    import torch

    from data_tools.dataset import open_dataset

    ds = open_dataset(root=root)
    loader = torch.utils.data.DataLoader(
        ds, batch_size=32, shuffle=True, num_workers=args.num_workers, persistent_workers=False
    )
    n = 0
    t0 = time.perf_counter()
    for _ in range(args.read_epochs):
        for batch in loader:
            n += len(batch["index"])
    return n, time.perf_counter() - t0


def time_floor(root: str, args) -> tuple[int, float]:
    """The same frames the cheapest way: each video decoded once in order, numeric columns from parquet."""
    from data_tools.dataset import iter_episode_frames, read_columns
    from data_tools.schema import make_features

    numeric = [k for k, v in make_features().items() if v["dtype"] not in ("video", "image")]
    n = 0
    t0 = time.perf_counter()
    for _ in range(args.read_epochs):
        cols = read_columns(root, numeric)
        for _, frames in iter_episode_frames(root):
            n += len(frames)
        assert n % len(cols["index"]) == 0
    return n, time.perf_counter() - t0


def bench_read_vs_floor(root: str, args) -> dict:
    """Read and floor in interleaved blocks (ABBA order), medians of their frames/s."""
    read_fps, floor_fps, frames = [], [], 0
    for block in range(args.blocks):
        order = (time_read, time_floor) if block % 2 == 0 else (time_floor, time_read)
        for fn in order:
            n, seconds = fn(root, args)
            (read_fps if fn is time_read else floor_fps).append(n / seconds)
            if fn is time_read:
                frames = n
    return {
        "read_fps": float(np.median(read_fps)),
        "decode_floor_fps": float(np.median(floor_fps)),
        "read_fps_blocks": [round(x, 1) for x in read_fps],
        "decode_floor_fps_blocks": [round(x, 1) for x in floor_fps],
        "read_frames": frames,
        "num_workers": args.num_workers,
    }


def bench_formants(blocks: int) -> dict:
    from ucmr_policy.audio.formants import formant_features, formant_features_batch

    sr = DEFAULT_SAMPLE_RATE
    rng = np.random.default_rng(0)
    windows = (0.05 * rng.standard_normal((512, window_samples(sr)))).astype(np.float32)
    formant_features_batch(windows[:8], sr)
    batch_ms, single_ms = [], []
    for _ in range(blocks):
        t0 = time.perf_counter()
        formant_features_batch(windows, sr)
        batch_ms.append((time.perf_counter() - t0) * 1000 / len(windows))
        t0 = time.perf_counter()
        for w in windows[:128]:
            formant_features(w, sr)
        single_ms.append((time.perf_counter() - t0) * 1000 / 128)
    return {
        "formant_ms_per_window_batch": float(np.median(batch_ms)),
        "formant_ms_per_window_single": float(np.median(single_ms)),
    }


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="water")
    parser.add_argument("--demos", type=int, default=3)
    parser.add_argument("--explore", type=int, default=2)
    parser.add_argument("--image-size", type=int, default=96)
    parser.add_argument("--png", action="store_true", help="PNG frames instead of video")
    parser.add_argument("--num-workers", type=int, default=2)
    parser.add_argument("--read-epochs", type=int, default=1)
    parser.add_argument("--blocks", type=int, default=3, help="interleaved read/floor blocks (median of each)")
    parser.add_argument("--root", type=Path, default=None, help="keep the dataset here (default: a temp dir)")
    parser.add_argument("--background-write", choices=("on", "off"), default="off",
                        help="LeRobot writes in a second process, overlapping the simulation")  # fmt: skip
    args = parser.parse_args()
    if args.blocks < 1:
        parser.error("--blocks must be >= 1")

    from data_tools import quiet_third_party

    quiet_third_party()
    import lerobot.datasets  # noqa: F401  (a one-off ~5 s import: keep it out of the timings)

    with tempfile.TemporaryDirectory() as tmp:
        root = args.root or Path(tmp)
        collect = bench_collect(root, args)
        read = bench_read_vs_floor(collect["root"], args)
    formants = bench_formants(args.blocks)
    result = {
        "collect_fps": round(collect["collect_fps"], 2),
        "read_fps": round(read["read_fps"], 2),
        "read_overhead_ratio": round(read["decode_floor_fps"] / read["read_fps"], 3),
        "decode_floor_fps": round(read["decode_floor_fps"], 2),
        "read_fps_blocks": read["read_fps_blocks"],
        "decode_floor_fps_blocks": read["decode_floor_fps_blocks"],
        "blocks": args.blocks,
        "sim_only_fps": round(collect["sim_only_fps"], 2),
        "collect_frames": collect["collect_frames"],
        "read_frames": read["read_frames"],
        "num_workers": read["num_workers"],
        "image_size": args.image_size,
        "storage": "png" if args.png else "video",
        "background_write": args.background_write,
        "formant_ms_per_window_batch": round(formants["formant_ms_per_window_batch"], 4),
        "formant_ms_per_window_single": round(formants["formant_ms_per_window_single"], 4),
        "cpu_count": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
    }
    print(
        f"collect {result['collect_fps']:.1f} frames/s (simulation alone {result['sim_only_fps']:.1f}); "
        f"read through LeRobotDataset+DataLoader {result['read_fps']:.1f} frames/s vs decode floor "
        f"{result['decode_floor_fps']:.1f} frames/s (x{result['read_overhead_ratio']:.2f}); formants "
        f"{result['formant_ms_per_window_batch']:.3f} ms/window batched, "
        f"{result['formant_ms_per_window_single']:.3f} ms one at a time"
    )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
