"""How well does the listener hear how full the cup is? Its fill estimate against the simulator's truth.

    ucmr-fill-estimate                    # -> results/fill_estimate_sim.{json,md}
    ucmr-fill-estimate --episodes 4 --presets='[phone]' --pour_models='[events]' --out /tmp/fill

Why: issue 29 asks the listener (`ucmr_policy.audio.listener`, perception from the microphone alone) for a
fill estimate within the quantitative task's tolerance (±5 ml) over fills of 10-90 % of the cup, in
simulation with the phone's recording chain on, on episodes no listener setting was chosen on. This is
evaluation: the simulator's truth (the ml in the cup per frame, the ground-truth audio label) is read here to
score the estimate and nowhere the listener runs.

Protocol. Per task / target (water; quantitative at each of `quantitative_fractions`) and synthesis model
(`AudioConfig.pour_model`), `episodes` scripted-demonstrator episodes (`success` outcome, `performer`,
continuous mode, reset seeds `first_seed`, `first_seed` + 1, ...: a held-out range, far from the seeds the
listener's defaults were chosen on) are simulated once; every frame's audio window is kept, the reset's and
the final one included, so the last window is heard after the episode's last step. Each `presets` chain
(`ucmr_policy.audio.realism`, seeded per episode as `ucmr-collect` seeds it) turns that clean sound into a
recording, the listener runs over it, and `fill_estimate(...)` with the cup's radius and height gives the ml
per window. Scored: the final estimate (`ml[-1]`) against the final ml in the cup (signed error), and every
pour-in window's estimate (windows selected by the ground-truth label) against that window's ml. The
issue's target holds for a set when every episode whose true final fill lies in `fill_range` of the cup's
capacity (± the tolerance: the 10 % target sits on the edge) ends within the tolerance.
"""

from __future__ import annotations

from data_tools import cli
from data_tools.cli import run_cli

# isort: split

import sys
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

HELD_OUT_FIRST_SEED = 700_000  # the listener's defaults were chosen on seeds 100-111 and the real clip


@dataclass
class FillEstimateConfig:
    episodes: int = 20  # per task / target, synthesis model
    first_seed: int = HELD_OUT_FIRST_SEED
    tasks: list[str] = field(default_factory=lambda: ["water", "quantitative"])
    quantitative_fractions: list[float] | None = None  # None: the task's (QUANTITATIVE_FRACTIONS)
    presets: list[str] = field(default_factory=lambda: ["clean", "kitchen", "phone"])  # realism chains
    pour_models: list[str] | None = None  # None: every model the synthesiser has (POUR_MODELS)
    performer: str = "robot"
    cup: str | None = None  # None: the default cup
    fill_range: list[float] = field(default_factory=lambda: [0.1, 0.9])  # of the cup's capacity
    out: str = "results/fill_estimate_sim"

    def __post_init__(self) -> None:
        from ucmr_policy.audio.realism import REALISM_PRESETS
        from ucmr_policy.audio.synthesis import POUR_MODELS
        from ucmr_policy.constants import PERFORMERS

        problems = []
        if self.episodes < 1:
            problems.append(f"episodes must be >= 1, got {self.episodes}")
        if not self.tasks or [t for t in self.tasks if t not in ("water", "quantitative")]:
            problems.append(f"tasks must be a non-empty subset of ['water', 'quantitative'], got {self.tasks}")
        if self.quantitative_fractions is not None and not all(0 < f <= 1 for f in self.quantitative_fractions):
            problems.append(f"quantitative_fractions must lie in (0, 1], got {self.quantitative_fractions}")
        if not self.presets or [p for p in self.presets if p not in REALISM_PRESETS]:
            problems.append(f"presets must be a non-empty subset of {sorted(REALISM_PRESETS)}, got {self.presets}")
        if self.pour_models is not None and (not self.pour_models or set(self.pour_models) - set(POUR_MODELS)):
            problems.append(f"pour_models must be a non-empty subset of {list(POUR_MODELS)}, got {self.pour_models}")
        if self.performer not in PERFORMERS:
            problems.append(f"performer must be one of {PERFORMERS}, got {self.performer!r}")
        if len(self.fill_range) != 2 or not 0 <= self.fill_range[0] < self.fill_range[1] <= 1:
            problems.append(f"fill_range must be [low, high] with 0 <= low < high <= 1, got {self.fill_range}")
        if problems:
            raise ValueError("; ".join(problems))


@dataclass
class SimulatedPour:
    """One episode's clean audio windows (T, n) and, per window, the truth (evaluation only)."""

    seed: int
    audio: np.ndarray
    in_cup_ml: np.ndarray  # (T,) ml in the cup when the window ends
    labels: np.ndarray  # (T,) ground-truth audio label
    success: bool


def simulate_pour(env, seed: int, performer: str, target_fraction: float | None, steps: int) -> SimulatedPour:
    """A scripted successful pour from `env.reset(seed)`: every frame's window (reset and last included)."""
    from data_tools.collect import EpisodeSpec, _start_episode
    from ucmr_policy.constants import OBS_AUDIO

    spec = EpisodeSpec("fill", "demo", performer, seed, steps, outcome="success", target_fraction=target_fraction)
    obs, info, driver = _start_episode(env, spec)
    audio, ml, labels = [obs[OBS_AUDIO]], [info["in_target_ml"]], [info["audio_label"]]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(driver.act())
        audio.append(obs[OBS_AUDIO])
        ml.append(info["in_target_ml"])
        labels.append(info["audio_label"])
        if driver.done or terminated or truncated:
            break
    return SimulatedPour(seed, np.stack(audio).astype(np.float32), np.asarray(ml, float), np.asarray(labels),
                         bool(info["is_success"]))  # fmt: skip


def recorded(pour: SimulatedPour, preset: str, sample_rate: int) -> np.ndarray:
    """The episode's sound through the `preset` chain, seeded as `ucmr-collect` seeds an episode's chain."""
    from data_tools.collect import REALISM_STREAM
    from ucmr_policy.audio.realism import realism_preset

    chain = realism_preset(preset)
    if chain.is_identity:
        return pour.audio
    return chain.apply_windows(pour.audio, sample_rate, np.random.default_rng([pour.seed, REALISM_STREAM]))


def listened_fill(windows: np.ndarray, sample_rate: int, radius_m: float, height_m: float):
    """The listener's fill estimate (ml and std per window) of a recording: what is being measured."""
    from ucmr_policy.audio.listener import fill_estimate, listen

    return fill_estimate(listen(windows, sample_rate).resonance_hz, radius_m, height_m)


def episode_errors(
    pour: SimulatedPour, estimate, capacity_ml: float, fill_range: list[float], tolerance_ml: float
) -> dict:
    """One episode's scores: `estimate` (a FillEstimate of its recording) against the truth. A fill counts as
    in `fill_range` within the tolerance of its ends: the 10 % target's pours end a fraction of a ml either
    side of 10 % of the cup."""
    from ucmr_policy.constants import POUR_IN

    ml = np.asarray(estimate.ml, float)
    if ml.shape != pour.in_cup_ml.shape:
        raise ValueError(f"estimate has {ml.shape} windows, the episode {pour.in_cup_ml.shape}")
    error = ml - pour.in_cup_ml
    pour_in = pour.labels == POUR_IN
    low, high = fill_range[0] * capacity_ml - tolerance_ml, fill_range[1] * capacity_ml + tolerance_ml
    in_range = pour_in & (pour.in_cup_ml >= low) & (pour.in_cup_ml <= high)
    true_final = float(pour.in_cup_ml[-1])
    return {
        "seed": pour.seed,
        "success": pour.success,
        "windows": len(ml),
        "true_final_ml": round(true_final, 3),
        "estimated_final_ml": round(float(ml[-1]), 3),
        "estimated_final_std_ml": round(float(estimate.std_ml[-1]), 3),
        "final_error_ml": round(float(error[-1]), 3),
        "final_in_fill_range": bool(low <= true_final <= high),
        "pour_in_mean_abs_error_ml": round(float(np.mean(np.abs(error[pour_in]))), 3) if pour_in.any() else None,
        "pour_in_errors_ml": [round(float(e), 3) for e in error[pour_in]],
        "pour_in_in_range_errors_ml": [round(float(e), 3) for e in error[in_range]],
    }


def summarise(episodes: list[dict], tolerance_ml: float) -> dict:
    """Per set of episodes: the final error's mean ± sample std, max |error|, share within tolerance, and
    whether every episode with its true final fill in range ends within it; pour-in windows pooled."""
    from recipes.stats import mean_std

    final = np.asarray([e["final_error_ml"] for e in episodes], float)
    stated_std = np.asarray([e["estimated_final_std_ml"] for e in episodes], float)
    mean, std = mean_std(final)
    ranged = [e for e in episodes if e["final_in_fill_range"]]

    def windows(key: str) -> dict:
        err = np.abs(np.concatenate([np.asarray(e[key], float) for e in episodes]))
        if not len(err):
            return {"n_windows": 0}
        return {"n_windows": int(len(err)), "mean_abs_error_ml": round(float(err.mean()), 3),
                "max_abs_error_ml": round(float(err.max()), 3),
                "within_tolerance": round(float(np.mean(err <= tolerance_ml)), 4)}  # fmt: skip

    return {
        "n_episodes": len(episodes),
        "n_success": sum(e["success"] for e in episodes),
        "final_error_mean_ml": round(mean, 3),
        "final_error_std_ml": None if std is None else round(std, 3),
        "final_max_abs_error_ml": round(float(np.max(np.abs(final))), 3),
        "final_within_tolerance": round(float(np.mean(np.abs(final) <= tolerance_ml)), 4),
        # Is the listener's stated uncertainty honest? The share of final errors within twice its std.
        "final_within_2_std": round(float(np.mean(np.abs(final) <= 2 * stated_std)), 4),
        "n_in_fill_range": len(ranged),
        "in_range_all_within_tolerance": bool(ranged) and all(abs(e["final_error_ml"]) <= tolerance_ml for e in ranged),
        "pour_in": windows("pour_in_errors_ml"),
        "pour_in_in_range": windows("pour_in_in_range_errors_ml"),
    }


def target_key(task: str, fraction: float | None) -> str:
    return task if fraction is None else f"{task}_{round(100 * fraction)}"


def measure(cfg: FillEstimateConfig, estimator: Callable = listened_fill) -> dict:
    """Every (synthesis model, target) set simulated once and heard through each preset; `estimator` is the
    listener under test (swapped for a fake in tests)."""
    import ucmr_policy  # noqa: F401  (MUJOCO_GL before mujoco)
    from ucmr_policy.audio.synthesis import POUR_MODELS, AudioConfig, PouringSynth
    from ucmr_policy.constants import CONTINUOUS_EPISODE_TICKS, DEFAULT_CUP, QUANTITATIVE_FRACTIONS
    from ucmr_policy.envs.pouring_env import PouringEnv
    from ucmr_policy.envs.specs import resolve_task

    tolerance = resolve_task("quantitative").tolerance_ml  # the target: the quantitative task's
    fractions = list(QUANTITATIVE_FRACTIONS) if cfg.quantitative_fractions is None else cfg.quantitative_fractions
    targets = [(t, f) for t in cfg.tasks for f in ([None] if t == "water" else fractions)]
    models = list(POUR_MODELS) if cfg.pour_models is None else cfg.pour_models
    seeds = list(range(cfg.first_seed, cfg.first_seed + cfg.episodes))
    results: dict = {m: {p: {} for p in cfg.presets} for m in models}
    cup: dict = {}
    for model in models:
        for task, fraction in targets:
            env = PouringEnv(task=task, performer=cfg.performer, cup=cfg.cup or DEFAULT_CUP, action_mode="continuous",
                             render_mode=None, observe_pixels=False, target_fraction=fraction,
                             max_episode_steps=CONTINUOUS_EPISODE_TICKS)  # fmt: skip
            # The env builds the default synthesiser; this swaps in the asked model (reset reseeds it).
            env.synth = PouringSynth(AudioConfig(sample_rate=env.sample_rate, pour_model=model),
                                     np.random.default_rng(0))  # fmt: skip
            radius, height, capacity = env.cup.radius_m, env.cup.height_m, env.cup.capacity_ml
            cup = {"name": env.cup.name, "radius_m": radius, "height_m": height, "capacity_ml": round(capacity, 3)}
            per_preset: dict[str, list[dict]] = {p: [] for p in cfg.presets}
            for seed in seeds:
                pour = simulate_pour(env, seed, cfg.performer, fraction, CONTINUOUS_EPISODE_TICKS)
                for preset in cfg.presets:
                    estimate = estimator(recorded(pour, preset, env.sample_rate), env.sample_rate, radius, height)
                    per_preset[preset].append(episode_errors(pour, estimate, capacity, cfg.fill_range, tolerance))
            key = target_key(task, fraction)
            for preset, episodes in per_preset.items():
                stored = [{k: v for k, v in e.items() if not k.endswith("_errors_ml")} for e in episodes]  # pooled
                results[model][preset][key] = {"target_ml": round(env.target_ml, 3),
                                               **summarise(episodes, tolerance), "episodes": stored}  # fmt: skip
            env.close()
            means = ", ".join(f"{p} {results[model][p][key]['final_error_mean_ml']:+.2f} ml" for p in cfg.presets)
            print(f"{model} {key}: mean final error {means}", flush=True)
    from ucmr_policy.audio.listener import ListenerConfig

    return {
        "seeds": {
            "first": seeds[0],
            "last": seeds[-1],
            "count": len(seeds),
            "held_out": "reset seeds no listener setting was chosen on (those were seeds 100-111 and the "
            "annotated real clip)",
        },
        "performer": cfg.performer,
        "cup": cup,
        "tolerance_ml": tolerance,
        "fill_range": list(cfg.fill_range),
        "pour_models": models,
        "presets": list(cfg.presets),
        "targets": [target_key(t, f) for t, f in targets],
        "listener_config": ListenerConfig().to_dict(),
        "target_met": {
            m: {
                p: all(r["in_range_all_within_tolerance"] or not r["n_in_fill_range"] for r in results[m][p].values())
                for p in cfg.presets
            }
            for m in models
        },
        "results": results,
    }


def run(cfg: FillEstimateConfig, argv: list[str] | None, estimator: Callable = listened_fill) -> dict:
    report = {"command": cli.command_line("ucmr-fill-estimate", argv), **measure(cfg, estimator)}
    report = cli.write_result(report, cfg.out, markdown)
    print(markdown(report))
    return report


def markdown(report: dict) -> str:
    from recipes.stats import format_pm, seeds_label

    tol, (low, high), s = report["tolerance_ml"], report["fill_range"], report["seeds"]
    cup = report["cup"]
    counts = [r["n_episodes"] for m in report["results"].values() for p in m.values() for r in p.values()]
    lines = [
        "# Fill estimate from sound, in simulation (the listener against the simulator's truth)",
        "",
        f"Scripted successful pours ({report['performer']} performer), held-out reset seeds {s['first']}-{s['last']} "
        f"per row; cup {cup['name']} ({cup['capacity_ml']:.0f} ml). Final error: the listener's fill estimate at the "
        f"episode's last window minus the ml in the cup, {seeds_label(counts)} (one episode per seed); "
        "stated std: the estimate's own standard deviation (`FillEstimate.std_ml`). In range: "
        f"episodes whose true final fill is {100 * low:.0f}-{100 * high:.0f} % of the cup's capacity (±{tol:g} ml); "
        f"target: every one of them within ±{tol:g} ml. Pour-in windows (selected by the ground-truth label), "
        "pooled over the row's episodes: those with the true fill in range.",
        "",
        "| pour model | chain | target | episodes (successes) | final error ml | max \\|final error\\| ml "
        f"| final within ±{tol:g} ml | final within 2 stated std | in range: n, all within "
        f"| pour-in windows: n, mean \\|error\\| ml, within ±{tol:g} ml |",
        "|---|---|---|--:|--:|--:|--:|--:|---|---|",
    ]  # fmt: skip
    for model, presets in report["results"].items():
        for preset, rows in presets.items():
            for key, r in rows.items():
                w = r["pour_in_in_range"]
                window_cell = (f"{w['n_windows']}, {w['mean_abs_error_ml']:.2f}, {100 * w['within_tolerance']:.0f} %"
                               if w["n_windows"] else "0")  # fmt: skip
                in_range = (f"{r['n_in_fill_range']}, {'yes' if r['in_range_all_within_tolerance'] else 'no'}"
                            if r["n_in_fill_range"] else "0, -")  # fmt: skip
                lines.append(
                    f"| {model} | {preset} | {key} | {r['n_episodes']} ({r['n_success']}) "
                    f"| {format_pm(r['final_error_mean_ml'], r['final_error_std_ml'], 2)} "
                    f"| {r['final_max_abs_error_ml']:.2f} | {100 * r['final_within_tolerance']:.0f} % "
                    f"| {100 * r['final_within_2_std']:.0f} % "
                    f"| {in_range} | {window_cell} |"
                )
    lines += ["", "Target met (every in-range episode within tolerance, every target):", ""]
    for model, presets in report["target_met"].items():
        lines.append(f"- {model}: " + ", ".join(f"{p} {'yes' if met else 'no'}" for p, met in presets.items()))
    lines += ["", f"From: `{report['command']}`"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    return run_cli(FillEstimateConfig, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
