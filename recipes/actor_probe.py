"""What the actor can read from its inputs: linear probes on rollouts for the in-cup volume, the tilt,
the step and "has poured already".

    ucmr-actor-probe --encoder_path outputs/reproduce/cpu/encoder_ucmr/encoder \
        --out results/actor_probe_cpu_water

Issue 30's question before `policy.actor_inputs` is piloted: in a 10-step pour that succeeds with
"tilt three or four times, then untilt", can the paper's actor (the frozen encoder's features of the
current image) tell how much is in the cup, how far it has tilted and how late it is? Plays
tilt-biased random macro-action episodes (as `ucmr-reward-landscape` does) on *selection* seeds,
keeps every observation the actor would act on (the reset frame and each step's end) with the
simulator's truth beside it (in-cup ml, tilt, step; for this analysis only, never a training input),
and fits, per input set (`features`, `features+clock+state`, `clock+state`), a ridge regression
(in-cup ml, tilt, step: R^2) and a logistic regression ("has poured already" among observations
whose tilt has been seen both before and after a pour: accuracy beside the majority rate), scored
by grouped k-fold cross-validation (an episode's observations in one fold). Writes `<out>.json`
and `<out>.md`.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

from dataclasses import dataclass, field

import numpy as np
import torch

from recipes.reward_landscape import tilt_biased_sequences
from ucmr_policy.constants import ACTOR_INPUTS, EPISODE_MACRO_STEPS, SELECTION_SEEDS
from ucmr_policy.encoders.checkpoint import saved_weights_fingerprint

PROBE_INPUTS = (*ACTOR_INPUTS, "clock+state")
POURED_ML = 1.0  # "has poured already": more than this has left the source (cup and table)
MIN_CLASS_SHARE = 0.1  # a tilt is probed for "has poured" where each answer is at least this share
SEED_START = SELECTION_SEEDS.start + 50_000  # selection seeds the landscapes' episodes do not use


@dataclass
class ActorProbeConfig:
    encoder_path: str | None = None
    train_config: str = "recipes/configs/policy_cpu.yaml"  # the env (task, cup, image size) of the runs
    train_overrides: list[str] = field(default_factory=list)
    episodes: int = 160
    folds: int = 5
    seed: int = 0
    out: str = "results/actor_probe_cpu_water"

    def __post_init__(self) -> None:
        problems = []
        if not self.encoder_path:
            problems.append("--encoder_path is required (a saved UCMR encoder)")
        if self.episodes < 2 * self.folds:
            problems.append(f"episodes ({self.episodes}) must be at least twice folds ({self.folds})")
        if self.folds < 2:
            problems.append(f"folds must be >= 2, got {self.folds}")
        if not SELECTION_SEEDS.holds(SEED_START, self.episodes):
            problems.append(f"{self.episodes} episodes from seed {SEED_START} leave {SELECTION_SEEDS!r}")
        if problems:
            raise cli.ConfigError("; ".join(problems))


def _truth(info: dict, i: int) -> tuple[float, float, float]:
    return float(info["in_target_ml"][i]), float(info["spilled_ml"][i]), float(info["tilt_deg"][i])


def play(envs, policy, sequences: list[list[int]], seeds: list[int]) -> dict[str, np.ndarray]:
    """Every observation an actor acts on or ends with, per frame: features, joints, step, episode and
    the truth (in-cup ml, ml poured out of the source, tilt in degrees)."""
    from ucmr_policy.rl.rollout import final_view, images_of, states_of

    n = envs.num_envs
    rows: dict[str, list] = {k: [] for k in ("features", "state", "step", "episode", "in_cup", "poured", "tilt")}

    def keep(features, states, step, episodes, truths):
        for i, (ep, truth) in enumerate(zip(episodes, truths, strict=True)):
            if ep is None:
                continue
            rows["features"].append(features[i].numpy())
            rows["state"].append(states[i].numpy())
            rows["step"].append(step)
            rows["episode"].append(ep)
            in_cup, spilled, tilt = truth
            rows["in_cup"].append(in_cup)
            rows["poured"].append(in_cup + spilled)
            rows["tilt"].append(tilt)

    for start in range(0, len(seeds), n):
        ids = list(range(start, min(start + n, len(seeds))))
        pad = ids + [ids[-1]] * (n - len(ids))
        obs, info = envs.reset(seed=[seeds[i] for i in pad])
        alive = np.array([k < len(ids) for k in range(n)])
        keep(policy.features(images_of(obs)), states_of(obs), 0, [pad[k] if alive[k] else None for k in range(n)],
             [_truth(info, k) for k in range(n)])  # fmt: skip
        for t in range(EPISODE_MACRO_STEPS):
            obs, _, term, trunc, info = envs.step(np.array([sequences[i][t] for i in pad]))
            done = np.asarray(term) | np.asarray(trunc)
            images, states, _ = final_view(obs, info, done)
            truths = [_truth(info["final_info"] if done[k] else info, k) for k in range(n)]
            keep(policy.features(images), states, t + 1, [pad[k] if alive[k] else None for k in range(n)], truths)
            alive &= ~done
            if not alive.any():
                break
    return {k: np.asarray(v) for k, v in rows.items()}


def inputs_of(frames: dict[str, np.ndarray], name: str) -> np.ndarray:
    clock = frames["step"][:, None] / EPISODE_MACRO_STEPS
    parts = {"features": [frames["features"]], "features+clock+state": [frames["features"], clock, frames["state"]],
             "clock+state": [clock, frames["state"]]}[name]  # fmt: skip
    return np.concatenate(parts, 1).astype(np.float64)


def poured_subset(frames: dict[str, np.ndarray], tilt_step_deg: float) -> np.ndarray:
    """Observations at a tilt (rounded to the macro tilt step) seen both before and after a pour."""
    bucket = np.round(frames["tilt"] / tilt_step_deg)
    poured = frames["poured"] > POURED_ML
    keep = np.zeros(len(bucket), bool)
    for b in np.unique(bucket):
        at = bucket == b
        wet = int(poured[at].sum())
        if min(wet, int(at.sum()) - wet) >= MIN_CLASS_SHARE * at.sum():
            keep |= at
    return keep


def probe_scores(frames: dict[str, np.ndarray], folds: int, tilt_step_deg: float) -> dict:
    from sklearn.linear_model import LogisticRegression, RidgeCV
    from sklearn.model_selection import GroupKFold, cross_val_predict
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    groups, cv = frames["episode"], GroupKFold(n_splits=folds)
    subset = poured_subset(frames, tilt_step_deg)
    poured = (frames["poured"] > POURED_ML)[subset]
    out = {}
    for name in PROBE_INPUTS:
        x = inputs_of(frames, name)
        row = {}
        for target in ("in_cup", "tilt", "step"):
            y = frames[target].astype(np.float64)
            model = make_pipeline(StandardScaler(), RidgeCV(alphas=np.logspace(-2, 4, 13)))
            pred = cross_val_predict(model, x, y, groups=groups, cv=cv)
            row[f"{target}_r2"] = round(float(1 - ((y - pred) ** 2).sum() / ((y - y.mean()) ** 2).sum()), 4)
        if subset.sum() >= folds and len(np.unique(groups[subset])) >= folds:
            model = make_pipeline(StandardScaler(), LogisticRegression(C=0.1, max_iter=5000))
            pred = cross_val_predict(model, x[subset], poured, groups=groups[subset], cv=cv)
            row["has_poured_accuracy"] = round(float((pred == poured).mean()), 4)
        out[name] = row
    return {
        "probes": out,
        "has_poured_frames": int(subset.sum()),
        "has_poured_majority": round(float(max(poured.mean(), 1 - poured.mean())), 4) if subset.any() else None,
    }


def run(cfg: ActorProbeConfig, argv: list[str] | None = None) -> dict:
    from recipes.train_policy import build_policy, make_vector_env
    from ucmr_policy.envs.pouring_env import PouringConfig
    from ucmr_policy.rl.train import PolicyTrainConfig

    torch.set_num_threads(1)
    tcfg = cli.parse_config(
        PolicyTrainConfig,
        [f"--config_path={cfg.train_config}", f"--encoder_path={cfg.encoder_path}", *cfg.train_overrides],
    )
    policy = build_policy(cfg.encoder_path)
    envs = make_vector_env(tcfg.env, tcfg.max_steps)
    seeds = list(range(SEED_START, SEED_START + cfg.episodes))
    try:
        frames = play(envs, policy, tilt_biased_sequences(np.random.default_rng(cfg.seed), cfg.episodes), seeds)
    finally:
        envs.close()
    summary = {
        "command": cli.command_line("ucmr-actor-probe", argv),
        "task": tcfg.env.task,
        "cup": tcfg.env.cup,
        "encoder_path": cfg.encoder_path,
        "encoder_fingerprint": saved_weights_fingerprint(cfg.encoder_path),
        "seed_ranges": {"selection": [seeds[0], seeds[-1] + 1]},
        "episodes": cfg.episodes,
        "frames": len(frames["step"]),
        "folds": cfg.folds,
        **probe_scores(frames, cfg.folds, PouringConfig().macro_tilt_deg),
    }
    return cli.write_result(summary, cfg.out, markdown)


def markdown(summary: dict) -> str:
    rows = summary["probes"]
    return "\n".join([
        f"# What the actor can read from its inputs ({summary['task']}, {summary['cup']})", "",
        f"`{summary['command']}`", "",
        f"{summary['frames']} observations of {summary['episodes']} tilt-biased random episodes on selection seeds "
        f"{summary['seed_ranges']['selection'][0]}-{summary['seed_ranges']['selection'][1] - 1}; linear probes, "
        f"{summary['folds']}-fold cross-validation grouped by episode. R^2 of a ridge regression for the in-cup "
        "volume, the tilt and the step; accuracy of a logistic regression for \"has poured already\" among the "
        f"{summary['has_poured_frames']} observations at tilts seen both before and after a pour "
        f"(majority rate {summary['has_poured_majority']}).", "",
        "| actor inputs | in-cup ml R^2 | tilt R^2 | step R^2 | has poured, accuracy |", "|---|--:|--:|--:|--:|",
        *[f"| {name} | {r['in_cup_r2']} | {r['tilt_r2']} | {r['step_r2']} | {r.get('has_poured_accuracy', '-')} |"
          for name, r in rows.items()],
        "",
    ])  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(ActorProbeConfig, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
