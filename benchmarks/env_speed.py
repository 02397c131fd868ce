"""Env control steps per second on one core, against the floor of what the env must do anyway.

Floor = bare `mj_step` for the same simulated time (25 x 2 ms per 50 ms tick, same model) +
a bare 96x96 render of the same scene. The env adds IK, the flow model, audio synthesis,
the liquid overlay and observation packing; `overhead_ratio` says what that costs.

    python benchmarks/env_speed.py [--ticks 600] [--image-size 96]

Prints a table, then one JSON object on the last line.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import ucmr_policy  # noqa: E402,F401
from ucmr_policy.envs.demonstrator import RandomExplorer  # noqa: E402
from ucmr_policy.envs.pouring_env import PouringEnv  # noqa: E402


def best_of(repeats: int, fn) -> float:
    return min(fn() for _ in range(repeats))


def time_env(observe_pixels: bool, ticks: int, image_size: int) -> float:
    env = PouringEnv(task="water", action_mode="continuous", image_size=image_size, observe_pixels=observe_pixels)
    env.reset(seed=0)
    explorer = RandomExplorer(env, np.random.default_rng(0))
    actions = [explorer.act() for _ in range(ticks)]
    env.reset(seed=0)
    for a in actions[:20]:  # warm-up (GL context, caches)
        env.step(a)
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset(seed=0)
    elapsed = (time.perf_counter() - start) / ticks
    env.close()
    return elapsed


def time_floor(ticks: int, image_size: int) -> tuple[float, float]:
    env = PouringEnv(task="water", action_mode="continuous", image_size=image_size)
    env.reset(seed=0)
    model, data = env.model, env.data
    substeps = env.config.physics_substeps
    start = time.perf_counter()
    for _ in range(ticks):
        mujoco.mj_step(model, data, nstep=substeps)
    step_s = (time.perf_counter() - start) / ticks
    renderer = mujoco.Renderer(model, image_size, image_size)
    option = env._scene_option
    for _ in range(10):
        renderer.update_scene(data, camera="main", scene_option=option)
        renderer.render()
    start = time.perf_counter()
    for _ in range(ticks):
        renderer.update_scene(data, camera="main", scene_option=option)
        renderer.render()
    render_s = (time.perf_counter() - start) / ticks
    renderer.close()
    env.close()
    return step_s, render_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=600)
    parser.add_argument("--image-size", type=int, default=96)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core

    env_norender = best_of(args.repeats, lambda: time_env(False, args.ticks, args.image_size))
    env_render = best_of(args.repeats, lambda: time_env(True, args.ticks, args.image_size))
    floors = [time_floor(args.ticks, args.image_size) for _ in range(args.repeats)]
    step_s = min(f[0] for f in floors)
    render_s = min(f[1] for f in floors)
    result = {
        "steps_per_s_render": round(1.0 / env_render, 1),
        "steps_per_s_norender": round(1.0 / env_norender, 1),
        "overhead_ratio": round(env_render / (step_s + render_s), 3),
        "overhead_ratio_norender": round(env_norender / step_s, 3),
        "floor_mj_step_ms_per_tick": round(step_s * 1e3, 3),
        "floor_render_ms": round(render_s * 1e3, 3),
        "env_ms_per_tick_render": round(env_render * 1e3, 3),
        "env_ms_per_tick_norender": round(env_norender * 1e3, 3),
        "image_size": args.image_size,
        "ticks": args.ticks,
        "targets": {"steps_per_s_render": ">= 100", "overhead_ratio": "<= 1.3"},
        "machine": f"{platform.processor() or platform.machine()}, 1 core pinned, MUJOCO_GL={os.environ['MUJOCO_GL']}",
    }
    for key, value in result.items():
        if key not in ("targets", "machine"):
            print(f"{key:>28}: {value}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
