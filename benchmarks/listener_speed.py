"""The listener's cost per 50 ms window beside the formant features', and what it adds to an env step.

    python benchmarks/listener_speed.py [--blocks 7] [--steps 60] [--profile-windows 400]

Why: issue 29's listener (`ucmr_policy.audio.listener`) is to run in the policy loop beside the formant
features of Eq. 4's reward, and the loop's target is at most 1.5x bare env stepping
(`benchmarks/policy_speed.py`). Two measurements, on one core, in interleaved blocks (so load from other
processes hits every workload alike), medians over blocks:

1. per window, on the windows of one scripted water pour through the phone recording chain: the listener
   streaming (`ResonanceListener.listen`, one window at a time), the listener batched over the recording
   (`listen`), `fill_estimate` over the recording's resonance, and the formant features one window at a
   time (`formant_features`) and batched (`formant_features_batch`);
2. per macro step of the training env (discrete mode, robot, 64 px frames, 48 kHz; one macro step = 20
   ticks, uniformly random actions from fixed seeds, resets excluded): bare `env.step`; `env.step` plus the
   step's formants (`step_formants` on `info["audio_chunk"]`, what the loop pays today); and plus the
   listener streaming over the step's 20 windows as well (one `ResonanceListener` per episode, reset with it),
   window by window (`listen`) and the step's windows in one call (`listen_chunk`, the same numbers) with the
   episode's `FillTracker` updated on them: what the listening reward (`rewards.listening.EpisodeHearing`)
   does per env and step.

The verdict is the policy loop's own, measured with the listening reward in it
(`benchmarks/policy_speed.py --audio_term listening`, committed as
`benchmarks/results/policy_speed_listening.txt`, another run): `listening_loop_overhead_ratio` against the
loop's target (<= 1.5). `projected_loop_overhead_ratio` is kept beside it for reference: the committed
Eq. 4 loop's ratio (`policy_speed.txt`) plus this run's chunked listener and fill tracker over a bare step,
an upper bound (in the loop the listener runs in the reward thread, beside the envs, and batched over
them: `listener_8_streams_per_env_ms_per_window`).
A cProfile of the streaming listener's top lines is printed before the JSON. The first line is a header
(command, date, commit, load); the last is one JSON object.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import pstats  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from bench_common import header, judge, pin_to_one_core, record_machine  # noqa: E402  (benchmarks/ is the script's folder)

import ucmr_policy  # noqa: E402,F401
from ucmr_policy.audio.formants import formant_features, formant_features_batch  # noqa: E402
from ucmr_policy.audio.listener import FillTracker, ResonanceListener, fill_estimate, listen  # noqa: E402
from ucmr_policy.audio.realism import realism_preset  # noqa: E402
from ucmr_policy.constants import OBS_AUDIO, window_samples  # noqa: E402
from ucmr_policy.envs.demonstrator import ScriptedPourer  # noqa: E402
from ucmr_policy.envs.pouring_env import PouringEnv  # noqa: E402
from ucmr_policy.rewards.multimodal import step_formants  # noqa: E402

LOOP_TARGET = 1.5  # the policy loop against bare env stepping (benchmarks/policy_speed.py)
POLICY_SPEED = Path(__file__).resolve().parent / "results" / "policy_speed.txt"
SIDE_BY_SIDE = 8  # envs heard together, as the CPU config's rollout has
POLICY_SPEED_LISTENING = Path(__file__).resolve().parent / "results" / "policy_speed_listening.txt"


def pour_windows(seed: int = 0) -> tuple[np.ndarray, int, float, float]:
    """One scripted successful water pour's windows through the phone chain, its rate and cup (radius, height)."""
    env = PouringEnv(task="water", performer="robot", action_mode="continuous", render_mode=None, observe_pixels=False)
    obs, _ = env.reset(seed=seed)
    driver = ScriptedPourer(env, np.random.default_rng(seed), "success")
    windows = [obs[OBS_AUDIO]]
    while not driver.done:
        obs, _, terminated, truncated, _ = env.step(driver.act())
        windows.append(obs[OBS_AUDIO])
        if terminated or truncated:
            break
    audio = realism_preset("phone").apply_windows(np.stack(windows), env.sample_rate, np.random.default_rng(seed))
    cup = env.cup.radius_m, env.cup.height_m
    env.close()
    return audio, env.sample_rate, *cup


def per_window_costs(windows: np.ndarray, sr: int, radius: float, height: float, blocks: int) -> dict:
    """ms per window of each workload, the median over interleaved blocks."""
    n = window_samples(sr)

    def stream():
        listener = ResonanceListener(sr, n)
        for w in windows:
            listener.listen(w)

    def streams(count: int = SIDE_BY_SIDE, per_step: int = 20):
        """`count` envs' recordings heard side by side a step at a time (the listening reward's
        `EpisodeHearing`: one `listen_streams` per step); per window of one recording."""
        listener = ResonanceListener(sr, n, streams=count)
        together = np.broadcast_to(windows, (count, *windows.shape))
        for lo in range(0, len(windows), per_step):
            listener.listen_streams(together[:, lo : lo + per_step])

    resonance = listen(windows, sr).resonance_hz
    workloads = {
        "listener_stream": stream,
        f"listener_{SIDE_BY_SIDE}_streams_per_env": streams,
        "listener_batch": lambda: listen(windows, sr),
        "fill_estimate": lambda: fill_estimate(resonance, radius, height),
        "formants_single": lambda: [formant_features(w, sr) for w in windows],
        "formants_batch": lambda: formant_features_batch(windows, sr),
    }
    for fn in workloads.values():  # warm-up: plans, caches
        fn()
    times: dict[str, list[float]] = {k: [] for k in workloads}
    for _ in range(blocks):
        for key, fn in workloads.items():
            t0 = time.perf_counter()
            fn()
            per = SIDE_BY_SIDE if key.startswith(f"listener_{SIDE_BY_SIDE}_streams") else 1  # one env's share
            times[key].append((time.perf_counter() - t0) * 1e3 / len(windows) / per)
    return {f"{key}_ms_per_window": round(float(np.median(v)), 4) for key, v in times.items()}


def make_env() -> PouringEnv:
    """The training env as `recipes.train_policy.make_vector_env` builds each of its envs."""
    return PouringEnv(task="water", performer="robot", action_mode="discrete", render_mode="rgb_array", image_size=64)


def time_steps(env: PouringEnv, steps: int, seed: int, work: str) -> float:
    """Seconds per macro step over `steps` random macro actions (episodes from seed, seed + 1, ...), each step
    followed by `work`: "bare", "formants" (of its audio chunk), "formants+listener" (streaming, window by
    window) or "formants+listener_chunk" (the step's 20 windows in one `listen_chunk`, and the fill tracker)."""
    rng = np.random.default_rng(seed)
    n = window_samples(env.sample_rate)
    listener = ResonanceListener(env.sample_rate, n)
    fill = FillTracker(env.cup.radius_m, env.cup.height_m)
    elapsed, done, episode = 0.0, 0, seed
    env.reset(seed=episode)
    while done < steps:
        action = int(rng.integers(env.action_space.n))
        t0 = time.perf_counter()
        _, _, terminated, truncated, info = env.step(action)
        if work != "bare":
            chunk = info["audio_chunk"]
            step_formants(chunk[None], env.sample_rate)
            if work == "formants+listener":
                for w in chunk.reshape(-1, n):
                    listener.listen(w)
            elif work == "formants+listener_chunk":  # the same numbers (tested), the step's windows at once
                fill.update(listener.listen_chunk(chunk.reshape(-1, n)).resonance_hz)
        elapsed += time.perf_counter() - t0
        done += 1
        if terminated or truncated:
            episode += 1
            env.reset(seed=episode)
            listener.reset()
            fill.reset()
    return elapsed / steps


def per_step_costs(steps: int, blocks: int) -> dict:
    env = make_env()
    works = ("bare", "formants", "formants+listener", "formants+listener_chunk")
    for work in works:
        time_steps(env, 5, 0, work)  # warm-up: GL context, plans
    times: dict[str, list[float]] = {w: [] for w in works}
    for block in range(blocks):
        for work in works:  # the same actions and seeds for every workload within a block
            times[work].append(time_steps(env, steps, 1000 * block, work))
    env.close()
    step = {w: float(np.median(v)) for w, v in times.items()}
    return {
        "bare_step_ms": round(step["bare"] * 1e3, 3),
        "step_formants_ms": round(step["formants"] * 1e3, 3),
        "step_formants_listener_ms": round(step["formants+listener"] * 1e3, 3),
        "formants_step_ratio": round(step["formants"] / step["bare"], 3),
        "formants_listener_step_ratio": round(step["formants+listener"] / step["bare"], 3),
        "listener_added_ratio": round((step["formants+listener"] - step["formants"]) / step["bare"], 3),
        "step_formants_listener_chunk_ms": round(step["formants+listener_chunk"] * 1e3, 3),
        "listener_chunk_added_ratio": round((step["formants+listener_chunk"] - step["formants"]) / step["bare"], 3),
    }


def committed_loop_ratio(path: Path = POLICY_SPEED) -> tuple[float | None, str | None]:
    """The policy loop's overhead ratio and commit from a committed policy_speed result, if there is one."""
    if not path.exists():
        return None, None
    last = json.loads(path.read_text().strip().splitlines()[-1])
    return float(last["overhead_ratio"]), last.get("commit")


def profile(windows: np.ndarray, sr: int, lines: int = 12) -> str:
    listener = ResonanceListener(sr, windows.shape[1])
    profiler = cProfile.Profile()
    profiler.enable()
    for w in windows:
        listener.listen(w)
    profiler.disable()
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(lines)
    return "\n".join(line for line in out.getvalue().splitlines() if line.strip())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blocks", type=int, default=7, help="interleaved blocks per measurement")
    parser.add_argument("--steps", type=int, default=60, help="macro steps per workload and block")
    parser.add_argument("--profile-windows", type=int, default=400)
    args = parser.parse_args()
    print(header("listener_speed.py", sys.argv[1:]), flush=True)
    pin_to_one_core()

    windows, sr, radius, height = pour_windows()
    result: dict = {"windows": len(windows), "sample_rate": sr}
    result.update(per_window_costs(windows, sr, radius, height, args.blocks))
    result["listener_stream_vs_formants_single"] = round(
        result["listener_stream_ms_per_window"] / result["formants_single_ms_per_window"], 3
    )
    result["listener_batch_vs_formants_batch"] = round(
        result["listener_batch_ms_per_window"] / result["formants_batch_ms_per_window"], 3
    )
    for key, value in result.items():
        print(f"  {key:>36}: {value}", flush=True)
    steps = per_step_costs(args.steps, args.blocks)
    for key, value in steps.items():
        print(f"  {key:>36}: {value}", flush=True)
    result.update(steps, steps_per_block=args.steps, blocks=args.blocks)
    loop, loop_commit = committed_loop_ratio()
    result["committed_loop_overhead_ratio"] = loop
    result["committed_loop_commit"] = loop_commit
    if loop is not None:
        result["projected_loop_overhead_ratio"] = round(loop + steps["listener_chunk_added_ratio"], 3)
    listening, listening_commit = committed_loop_ratio(POLICY_SPEED_LISTENING)
    result["listening_loop_overhead_ratio"] = listening
    result["listening_loop_commit"] = listening_commit
    if listening is not None:
        judge(result, result, {"listening_loop_overhead_ratio": ("<=", LOOP_TARGET)})
    repeat = np.resize(windows, (args.profile_windows, windows.shape[1]))
    print("cProfile of the streaming listener (tottime):")
    print(profile(repeat, sr))
    record_machine(result)
    print(f"meets targets: {result.get('meets_targets')} {result.get('targets')}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
