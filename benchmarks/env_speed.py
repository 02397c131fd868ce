"""Env control ticks per second on one core, against the floor of what the env must do anyway.

    python benchmarks/env_speed.py [--ticks 600] [--blocks 7] [--image-size 96]

Two workloads, each replayed from recorded actions (continuous mode, one tick per step):

* pour: `ScriptedPourer` episodes of the robot performer (intended outcomes success, spill and
  overpour in turn), so the ticks mix pour-in sound, pour-out sound, a drawn stream and noise;
  the mix is counted from `info["audio_label"]` and reported.
* explore: `RandomExplorer` episodes (random motion and tilting, occasional pouring).

Each runs rendered (96x96 frame every tick) and unrendered (`observe_pixels=False`, what RL
training mostly steps). The floor replays the same episodes without the env: the same initial
MuJoCo state, the recorded position-servo targets, bare `mj_step` for the same simulated time
(25 x 2 ms per 50 ms tick) and, for the rendered floor, a bare render of the same scene without
the material overlay. The env adds IK, the flow model, audio synthesis, the overlay and
observation packing; the ratios say what that costs. Env and floor run in interleaved blocks
(env, floor, env, floor, ...) so that load from other processes hits both alike; per-tick times
are block medians.

Targets (pour workload): `overhead_ratio_norender` <= 2.0, `overhead_ratio` <= 1.3 and
`ticks_per_s_render` >= 100. The first line is a header (command, date, commit, load), then a
table, then one JSON object on the last line.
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
from dataclasses import dataclass  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from bench_common import header, judge, pin_to_one_core, record_machine  # noqa: E402  (benchmarks/ is the script's folder)

import ucmr_policy  # noqa: E402,F401
from ucmr_policy.constants import LABEL_NAMES, OUTCOMES  # noqa: E402
from ucmr_policy.envs.demonstrator import RandomExplorer, ScriptedPourer  # noqa: E402
from ucmr_policy.envs.pouring_env import PouringEnv  # noqa: E402
from ucmr_policy.envs.scene import CAMERA_NAME  # noqa: E402

# On the pour workload: (comparison, bound) per figure.
TARGETS = {"overhead_ratio_norender": ("<=", 2.0), "overhead_ratio": ("<=", 1.3), "ticks_per_s_render": (">=", 100.0)}
WORKLOADS = ("pour", "explore")
MAX_EPISODE_TICKS = 300


@dataclass
class Episode:
    """One recorded episode: its reset seed, actions, MuJoCo start state and per-tick servo targets."""

    seed: int
    actions: list[np.ndarray]
    start_state: np.ndarray
    ctrls: np.ndarray  # (ticks, nu)


def make_env(image_size: int, observe_pixels: bool) -> PouringEnv:
    return PouringEnv(
        task="water",
        performer="robot",
        action_mode="continuous",
        image_size=image_size,
        observe_pixels=observe_pixels,
        max_episode_steps=MAX_EPISODE_TICKS,
    )


def record(workload: str, ticks: int, image_size: int) -> tuple[list[Episode], dict[str, int]]:
    """Episodes (seeds 0, 1, ...) until `ticks` ticks are recorded, and their audio-label counts."""
    env = make_env(image_size, observe_pixels=False)
    state_kind = mujoco.mjtState.mjSTATE_INTEGRATION
    episodes, labels = [], []
    seed = 0
    while sum(len(e.actions) for e in episodes) < ticks:
        env.reset(seed=seed)
        start = np.empty(mujoco.mj_stateSize(env.model, state_kind))
        mujoco.mj_getState(env.model, env.data, start, state_kind)
        rng = np.random.default_rng(seed)
        driver = (
            ScriptedPourer(env, rng, OUTCOMES[seed % len(OUTCOMES)]) if workload == "pour" else RandomExplorer(env, rng)
        )
        actions, ctrls = [], []
        while not driver.done:
            actions.append(driver.act())
            _, _, terminated, truncated, info = env.step(actions[-1])
            ctrls.append(env.data.ctrl.copy())
            labels.append(info["audio_label"])
            if terminated or truncated:
                break
        episodes.append(Episode(seed, actions, start, np.array(ctrls)))
        seed += 1
    env.close()
    counts = np.bincount(labels, minlength=len(LABEL_NAMES))
    return episodes, {name: int(c) for name, c in zip(LABEL_NAMES, counts, strict=True)}


def time_env(env: PouringEnv, episodes: list[Episode]) -> float:
    """Seconds per tick of `env.step` over the episodes (resets excluded)."""
    elapsed, n = 0.0, 0
    for episode in episodes:
        env.reset(seed=episode.seed)
        start = time.perf_counter()
        for action in episode.actions:
            env.step(action)
        elapsed += time.perf_counter() - start
        n += len(episode.actions)
    return elapsed / n


def time_floor(env: PouringEnv, episodes: list[Episode], renderer: mujoco.Renderer | None) -> float:
    """Seconds per tick of bare physics (and a bare render) replaying the same servo targets."""
    model, data = env.model, env.data
    substeps = env.config.physics_substeps
    state_kind = mujoco.mjtState.mjSTATE_INTEGRATION
    option = env.scene_option
    elapsed, n = 0.0, 0
    for episode in episodes:
        env.reset(seed=episode.seed)  # the performer's visibility and collisions, as in the env run
        mujoco.mj_setState(model, data, episode.start_state, state_kind)
        start = time.perf_counter()
        for ctrl in episode.ctrls:
            data.ctrl[:] = ctrl
            mujoco.mj_step(model, data, nstep=substeps)
            if renderer is not None:
                renderer.update_scene(data, camera=CAMERA_NAME, scene_option=option)
                renderer.render()
        elapsed += time.perf_counter() - start
        n += len(episode.ctrls)
    return elapsed / n


def measure(workload: str, args) -> dict:
    episodes, label_counts = record(workload, args.ticks, args.image_size)
    result: dict = {"ticks": sum(len(e.actions) for e in episodes), "episodes": len(episodes)}
    result["label_ticks"] = label_counts
    for rendered in (False, True):
        env = make_env(args.image_size, observe_pixels=rendered)
        renderer = mujoco.Renderer(env.model, args.image_size, args.image_size) if rendered else None
        time_env(env, episodes[:1])  # warm-up: GL context, caches
        time_floor(env, episodes[:1], renderer)
        env_s, floor_s = [], []
        for _ in range(args.blocks):
            env_s.append(time_env(env, episodes))
            floor_s.append(time_floor(env, episodes, renderer))
        env.close()
        if renderer is not None:
            renderer.close()
        suffix = "render" if rendered else "norender"
        env_tick, floor_tick = float(np.median(env_s)), float(np.median(floor_s))
        result[f"ticks_per_s_{suffix}"] = round(1.0 / env_tick, 1)
        result[f"env_ms_per_tick_{suffix}"] = round(env_tick * 1e3, 3)
        result[f"floor_ms_per_tick_{suffix}"] = round(floor_tick * 1e3, 3)
        result[f"overhead_ratio{'' if rendered else '_norender'}"] = round(env_tick / floor_tick, 3)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=600, help="per workload (whole episodes, at least this many)")
    parser.add_argument("--blocks", type=int, default=7, help="interleaved env/floor blocks per measurement")
    parser.add_argument("--image-size", type=int, default=96)
    args = parser.parse_args()
    print(header("env_speed.py", sys.argv[1:]), flush=True)
    pin_to_one_core()

    result: dict = {}
    for workload in WORKLOADS:
        measured = measure(workload, args)
        result[workload] = measured
        ticks, episodes, labels = measured["ticks"], measured["episodes"], measured["label_ticks"]
        print(f"{workload}: {ticks} ticks in {episodes} episodes, audio labels {labels}")
        for key, value in measured.items():
            if key not in ("ticks", "episodes", "label_ticks"):
                print(f"  {key:>26}: {value}")
    pour = result["pour"]
    judge(result, pour, TARGETS, prefix="pour.")
    result["image_size"] = args.image_size
    result["blocks"] = args.blocks
    record_machine(result)
    print(f"meets targets: {result['meets_targets']} {result['targets']}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
