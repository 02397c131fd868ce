"""MetaWorld render cost per frame, cheap vs default settings, against the state-only step of the same run.

    python benchmarks/metaworld_speed.py [--steps 40] [--blocks 7] [--sizes 64 128] [--task drawer-open-v3]

Three ways of stepping the same scripted-expert episode (same seed, same actions), each timed per
frame on one pinned core:

* state: `make_metaworld_env(observe_pixels=False)`, the physics, the wrapper and no image (the
  floor every rendered step pays too);
* cheap: the env's own rendering (`mujoco.Renderer` at the image size, shadows, reflections,
  skybox and multisampling off, corner frame flipped): render time = step time - state step time;
* default: MetaWorld's own `render()` (gymnasium's offscreen viewer, the scene's default flags and
  4x multisampling) at the same size, timed around the `render()` call alone.

They run in interleaved blocks (state, cheap, default, state, ...), so load from other processes
hits all alike; per-frame times are block medians. Ratios are against the state-only step of the
same run (how many state-only steps one frame costs). Target: the cheap setting renders a 64 px frame
at least 5x faster than the default (`speedup_cheap_vs_default_64` >= 5).
The first line is a header (command, date, commit, load); one JSON object is on the last line.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from bench_common import header, judge, pin_to_one_core, record_machine  # noqa: E402  (benchmarks/ is the script's folder)

import ucmr_policy  # noqa: E402,F401  (MUJOCO_GL before mujoco)
from ucmr_policy.fewshot.metaworld_env import make_metaworld_env, metaworld_sim  # noqa: E402

TARGETS = {"speedup_cheap_vs_default_64": (">=", 5.0)}
SEED = 0


def expert_actions(task: str, steps: int) -> list[np.ndarray]:
    env = make_metaworld_env(task, seed=SEED, horizon=steps, observe_pixels=False)
    env.reset()
    actions = []
    for _ in range(steps):
        actions.append(env.expert_action())
        env.step(actions[-1])
    env.close()
    return actions


def time_env_steps(env, actions: list[np.ndarray]) -> float:
    """Seconds per `env.step` replaying `actions` from the seeded reset (reset excluded)."""
    env.reset(seed=SEED)
    start = time.perf_counter()
    for action in actions:
        env.step(action)
    return (time.perf_counter() - start) / len(actions)


def time_default_renders(sim, actions: list[np.ndarray]) -> float:
    """Seconds per MetaWorld `render()` (only the call) along the same episode."""
    sim.seed(SEED)
    sim.reset()
    viewer = sim.mujoco_renderer._get_viewer("rgb_array")
    elapsed = 0.0
    for action in actions:
        sim.step(action)
        start = time.perf_counter()
        viewer.make_context_current()  # gymnasium's viewer does not, and another env's context may be current
        sim.render()
        elapsed += time.perf_counter() - start
    return elapsed / len(actions)


def measure(args) -> dict:
    actions = expert_actions(args.task, args.steps)
    state_env = make_metaworld_env(args.task, horizon=args.steps, observe_pixels=False)
    time_env_steps(state_env, actions[:5])  # warm-up
    result: dict = {}
    state_blocks: list[float] = []
    for size in args.sizes:
        cheap_env = make_metaworld_env(args.task, image_size=size, camera=args.camera, horizon=args.steps)
        sim = metaworld_sim(
            args.task, args.steps, render_mode="rgb_array", camera_name=args.camera, width=size, height=size
        )
        time_env_steps(cheap_env, actions[:5])
        time_default_renders(sim, actions[:5])
        state_s, cheap_s, default_s = [], [], []
        for _ in range(args.blocks):
            state_s.append(time_env_steps(state_env, actions))
            cheap_s.append(time_env_steps(cheap_env, actions))
            default_s.append(time_default_renders(sim, actions))
        cheap_env.close()
        sim.close()
        state_step = float(np.median(state_s))
        cheap_render = max(float(np.median(cheap_s)) - state_step, 0.0)
        default_render = float(np.median(default_s))
        state_blocks += state_s
        result[f"render_ms_cheap_{size}"] = round(cheap_render * 1e3, 2)
        result[f"render_ms_default_{size}"] = round(default_render * 1e3, 2)
        result[f"render_ratio_cheap_{size}"] = round(cheap_render / state_step, 2)
        result[f"render_ratio_default_{size}"] = round(default_render / state_step, 2)
        result[f"speedup_cheap_vs_default_{size}"] = round(default_render / max(cheap_render, 1e-9), 1)
    state_env.close()
    result["state_step_ms"] = round(float(np.median(state_blocks)) * 1e3, 3)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40, help="expert steps per block")
    parser.add_argument("--blocks", type=int, default=7, help="interleaved state/cheap/default blocks")
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--task", default="drawer-open-v3")
    parser.add_argument("--camera", default="corner")
    args = parser.parse_args()
    print(header("metaworld_speed.py", sys.argv[1:]), flush=True)
    pin_to_one_core()

    result = measure(args)
    for key, value in result.items():
        print(f"  {key:>30}: {value}")
    judge(result, result, TARGETS)
    result.update(task=args.task, camera=args.camera, steps=args.steps, blocks=args.blocks)
    record_machine(result)
    print(f"meets targets: {result['meets_targets']} {result['targets']}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
