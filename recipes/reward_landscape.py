"""How hard the macro-action task is, and which reward settings rank its successes highest.

    ucmr-reward-landscape --encoder_path outputs/encoder_cpu/encoder \
        --dataset_root outputs/datasets/cpu/water --out results/reward_landscape_cpu_water

Plays fixed macro-action sequences (a small grammar: k tilts, h holds, then untilts), tilt-biased and
uniformly random sequences once, on *validation* start seeds (from 500,000; the test split's seeds
are never looked at), keeping each step's encoder features and formants, what the listener heard in
it (the fill of the task's cup at the step's end and the share of its windows where pour-out was
heard) and each episode's success (simulator truth, for this analysis only). Then scores every
candidate reward setting (alignment, window, feature centring, demo combination, audio weight) on the
same episodes: how many of the 10 best-rewarded episodes are successes (what RL climbs towards), the
AUC (the chance that a random success out-scores a random failure) and the mean summed reward of each.
The policy config's reward is chosen from this table. A second table scores the terms one by one and
together on the same episodes: the image term alone, Eq. 4's formant term alone and with the image
term, and the listening term (`reward.audio_term=listening`: each of its targets, alignments and
pour-out penalties) alone and with the image term. With `--policies '[<run>, ...]'` it also plays
each trained run's greedy policy on the validation seeds and reports what it does, whether it
succeeds and what the configured reward pays for it beside the best-paid success and failure:
whether a stalled run sits on a reward maximum (the reward is wrong) or below a better-paid success
it did not find (the search is).
Writes `<out>.json` and `<out>.md`.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import collections
import dataclasses
import itertools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ucmr_policy.constants import DEFAULT_CUP, EPISODE_MACRO_STEPS, MACRO_ACTIONS, SELECTION_SEEDS
from ucmr_policy.encoders.checkpoint import saved_weights_fingerprint

TILT, UNTILT, UP, DOWN = (MACRO_ACTIONS.index(a) for a in ("+tilt", "-tilt", "+z", "-z"))
VALIDATION_SEED_START = SELECTION_SEEDS.start  # every choice the landscapes inform is made on these (docs/protocol.md)


@dataclass
class RewardLandscapeConfig:
    encoder_path: str | None = None
    dataset_root: str | None = None
    train_config: str = "recipes/configs/policy_cpu.yaml"
    train_overrides: list[str] = dataclasses.field(default_factory=list)  # e.g. '[--env.task=sand]', as a part's
    random_episodes: int = 240  # tilt-biased random sequences
    uniform_episodes: int = 120  # uniformly random sequences: what an untrained policy does
    seeds_per_sequence: int = 6
    seed: int = 0
    policies: list[str] = dataclasses.field(default_factory=list)  # trained run dirs (or policy folders)
    policy_episodes: int = 16  # validation seeds each trained policy is played on
    # A `recipes.solvability` report: its beam-found successes for this task are played again (on the
    # report's own start seeds) and join the scored episodes, for tasks whose successes are too narrow
    # for the grammar and random sequences to hit (the quantitative task's +-5 ml).
    solvability: str | None = None
    out: str = "results/reward_landscape_cpu_water"

    def __post_init__(self) -> None:
        if not self.encoder_path or not self.dataset_root:
            raise ValueError("--encoder_path and --dataset_root are required")


def grammar() -> list[list[int]]:
    """k tilts, then h holds (+z, -z, ... in turn), then untilts to the end of the 10 steps (k = 0:
    never pouring, what a policy that games the image term would do)."""
    out = []
    for k in range(EPISODE_MACRO_STEPS + 1):
        for h in range(EPISODE_MACRO_STEPS - k + 1):
            holds = [(UP, DOWN)[i % 2] for i in range(h)]
            out.append([TILT] * k + holds + [UNTILT] * (EPISODE_MACRO_STEPS - k - h))
    return out


def candidate_rewards(base) -> list:
    """Every combination of alignment, window, centring, demo combination and audio weight."""
    grid = itertools.product(("progress", "time"), (0.0, 1.0, 2.0), (False, True), ("max", "mean"), (0.5, 0.75))
    return [
        dataclasses.replace(base, alignment=a, window=w, center_image=c, combine=m, gamma_audio=g, gamma_image=1.0 - g)
        for a, w, c, m, g in grid
    ]


def play(
    envs, policy, sample_rate: int, seeds: list[int], sequences=None, actor=None, cup: str = DEFAULT_CUP
) -> list[dict]:
    """Each episode from its seed, driven by its fixed macro-action sequence or by `actor(obs, t)` (env
    actions, e.g. a trained policy's greedy ones): the sequence, per-step features (T, D) and formants
    (T, W, F) through `policy`'s encoder, what the listener heard per step in `cup` (the envs' cup: the
    fill fraction at the step's end and the pour-out share of its windows, (T,) each), and the outcome."""
    from ucmr_policy.rewards.listening import CupGeometry, EpisodeHearing
    from ucmr_policy.rewards.multimodal import step_formants
    from ucmr_policy.rl.rollout import final_view

    if (sequences is None) == (actor is None):
        raise ValueError("play needs either fixed sequences or an actor")
    n, out = envs.num_envs, []
    for start in range(0, len(seeds), n):
        sds = seeds[start : start + n]
        count, pad = len(sds), n - len(sds)
        sds = sds + [sds[-1]] * pad
        seqs = None if sequences is None else sequences[start : start + n] + [sequences[start + count - 1]] * pad
        obs, _ = envs.reset(seed=sds)
        alive, fin = np.ones(n, bool), [None] * n
        hearing = EpisodeHearing(n, sample_rate, CupGeometry.of(cup))
        feats, forms, taken, lengths, fills, pour_outs = [], [], [], np.zeros(n, int), [], []
        for t in range(EPISODE_MACRO_STEPS):
            action = np.array([s[t] for s in seqs]) if seqs is not None else actor(obs, t)
            taken.append(action.argmax(-1) if action.ndim == 2 else action)
            obs, _, term, trunc, info = envs.step(action)
            done = np.asarray(term) | np.asarray(trunc)
            images, _, audio = final_view(obs, info, done)
            feats.append(policy.features(images))
            forms.append(step_formants(audio, sample_rate))
            heard = hearing.hear(audio)
            fills.append(heard.fill_fraction)
            pour_outs.append(heard.pour_out_share)
            lengths += alive
            for i in np.flatnonzero(done & alive):
                fi = info["final_info"]
                fin[i] = (bool(fi["is_success"][i]), float(fi["in_target_ml"][i]), float(fi["spilled_ml"][i]))
            alive &= ~done
            if not alive.any():
                break
        feats, forms, taken = torch.stack(feats, 1), np.stack(forms, 1), np.stack(taken, 1)
        fills, pour_outs = np.stack(fills, 1), np.stack(pour_outs, 1)
        for i in range(count):
            sequence = seqs[i] if seqs is not None else [int(a) for a in taken[i, : lengths[i]]]
            out.append({"sequence": sequence, "seed": sds[i], "success": fin[i][0], "in_target_ml": fin[i][1],
                        "spilled_ml": fin[i][2], "features": feats[i, : lengths[i]],
                        "formants": forms[i, : lengths[i]], "heard_fill": fills[i, : lengths[i]],
                        "pour_out_share": pour_outs[i, : lengths[i]]})  # fmt: skip
    return out


def greedy_actor(envs, policy_dir: str):
    """A trained run's (or policy folder's) greedy actions, in the envs' action format."""
    from ucmr_policy.policies.ucmr import UCMRPolicy
    from ucmr_policy.rl.evaluate import greedy_actions

    path = Path(policy_dir)
    if (path / "checkpoint" / "policy").is_dir():
        path = path / "checkpoint" / "policy"
    return greedy_actions(UCMRPolicy.from_pretrained(str(path)).eval(), envs, EPISODE_MACRO_STEPS)


def searched_successes(report_path: str, task: str, target_ml: float) -> tuple[list[list[int]], list[int]]:
    """The successful action sequences `recipes.solvability` found for `task` and the start seeds it found
    them from. Its report must be for the same target volume."""
    report = json.loads(Path(report_path).read_text())
    entry = report["tasks"].get(task)
    if entry is None:
        raise ValueError(f"--solvability {report_path} has no task {task!r} (it has {sorted(report['tasks'])})")
    if abs(entry["target_ml"] - target_ml) > 1e-6:
        raise ValueError(f"--solvability {report_path} searched {task} for {entry['target_ml']} ml; this env's "
                         f"target is {target_ml} ml")  # fmt: skip
    found = [s for s in entry["searches"] if s["success"] is not None]
    return [s["success"]["actions"] for s in found], [s["seed"] for s in found]


def policy_rows(tcfg, bank, policy, envs, cfg: RewardLandscapeConfig, everything: list[dict]) -> list[dict]:
    """Per trained run: its greedy sequences, successes and summed reward under the configured reward."""
    from ucmr_policy.rewards.multimodal import MultimodalReward

    reward = MultimodalReward(bank, tcfg.reward)
    pay = episode_rewards(reward, everything)
    success = np.array([e["success"] for e in everything])
    best_success = _max(pay[success])
    best_failure = _max(pay[~success])
    seeds = [VALIDATION_SEED_START + i for i in range(cfg.policy_episodes)]
    rows = []
    for run_dir in cfg.policies:
        played = play(envs, policy, tcfg.env.sample_rate, seeds, actor=greedy_actor(envs, run_dir), cup=tcfg.env.cup)
        sequences = [e["sequence"] for e in played]
        totals = episode_rewards(reward, played)
        common = collections.Counter(tuple(s) for s in sequences).most_common(1)[0]
        rows.append({
            "run": run_dir, "successes": f"{sum(e['success'] for e in played)}/{len(played)}",
            "mean_in_target_ml": _mean([e["in_target_ml"] for e in played]),
            "mean_reward": _mean(totals), "most_common_sequence": list(common[0]),
            "most_common_count": common[1], "best_success_reward": best_success,
            "best_failure_reward": best_failure,
        })  # fmt: skip
    return rows


def step_hearing(episodes: list[dict], idx: list[int], t: int):
    """What the listener heard in step t of the episodes `idx` (None for episodes played without it)."""
    from ucmr_policy.rewards.listening import StepHearing

    if any("heard_fill" not in episodes[i] for i in idx):
        return None
    return StepHearing(
        np.array([episodes[i]["heard_fill"][t] for i in idx]), np.array([episodes[i]["pour_out_share"][t] for i in idx])
    )


def episode_rewards(reward, episodes: list[dict]) -> np.ndarray:
    """Summed reward of every played episode under one reward setting."""
    totals = np.zeros(len(episodes))
    for t in range(EPISODE_MACRO_STEPS):
        idx = [i for i, e in enumerate(episodes) if len(e["features"]) > t]
        if not idx:
            break
        feats = torch.stack([episodes[i]["features"][t] for i in idx])
        forms = np.stack([episodes[i]["formants"][t] for i in idx])
        r, _ = reward(feats, forms, np.full(len(idx), t + 1), heard=step_hearing(episodes, idx, t))
        totals[idx] += r.numpy()
    return totals


def auc(scores: np.ndarray, positive: np.ndarray) -> float | None:
    """P(score of a random positive > score of a random negative), ties counted half."""
    pos, neg = scores[positive], scores[~positive]
    if not len(pos) or not len(neg):
        return None
    greater = (pos[:, None] > neg[None, :]).mean() + 0.5 * (pos[:, None] == neg[None, :]).mean()
    return round(float(greater), 4)


def score_rewards(tcfg, bank, episodes: list[dict]) -> list[dict]:
    from ucmr_policy.rewards.multimodal import MultimodalReward

    success = np.array([e["success"] for e in episodes])
    rows = []
    for cand in candidate_rewards(tcfg.reward):
        totals = episode_rewards(MultimodalReward(bank, cand), episodes)
        top = np.argsort(-totals)[:10]
        rows.append({
            "alignment": cand.alignment, "window": cand.window, "center_image": cand.center_image,
            "combine": cand.combine, "gamma_audio": cand.gamma_audio, "auc": auc(totals, success),
            "mean_reward_success": _mean(totals[success]), "mean_reward_failure": _mean(totals[~success]),
            "successes_among_top_10": int(success[top].sum()),
        })  # fmt: skip
    # What RL climbs to is the top of the reward: rank by the successes among the 10 best-rewarded
    # episodes first, then by AUC.
    return sorted(rows, key=lambda r: (-r["successes_among_top_10"], -(r["auc"] or 0.0)))


def score_variants(tcfg, bank, episodes: list[dict]) -> dict:
    """The configured reward and its single-modal variants (Table III's rewards) against the simulator's
    verdict on the same episodes: {variant: AUC, mean reward of successes and failures, successes among
    the 10 best-paid}. What a reward that cannot rank successes first gives RL to climb."""
    from ucmr_policy.rewards.multimodal import REWARD_VARIANTS, MultimodalReward

    success = np.array([e["success"] for e in episodes])
    out = {}
    for variant in REWARD_VARIANTS:
        totals = episode_rewards(MultimodalReward(bank, dataclasses.replace(tcfg.reward, variant=variant)), episodes)
        out[variant] = {"auc": auc(totals, success), "mean_reward_success": _mean(totals[success]),
                        "mean_reward_failure": _mean(totals[~success]),
                        "successes_among_top_10": int(success[np.argsort(-totals)[:10]].sum())}  # fmt: skip
    return out


AUDIO_TERM_ROWS = (  # (terms, variant, audio_term): each term alone and with the image term
    ("image", "image", "formants"),
    ("formants", "audio", "formants"),
    ("formants + image", "multimodal", "formants"),
    ("listening", "audio", "listening"),
    ("listening + image", "multimodal", "listening"),
)
LISTENING_GRID = (("aligned", "final"), ("progress", "time"), (0.0, 1.0))  # target, alignment, pour-out penalty


def audio_term_settings(base) -> list:
    """The configured reward with each term alone and together; the listening rows over its grid."""
    out = []
    for terms, variant, audio_term in AUDIO_TERM_ROWS:
        if audio_term == "formants":
            out.append((terms, dataclasses.replace(base, variant=variant, audio_term=audio_term)))
            continue
        for target, alignment, penalty in itertools.product(*LISTENING_GRID):
            out.append((terms, dataclasses.replace(
                base, variant=variant, audio_term=audio_term, listening_target=target, alignment=alignment,
                pour_out_penalty=penalty)))  # fmt: skip
    return out


def score_audio_terms(tcfg, bank, episodes: list[dict]) -> list[dict]:
    """Each term alone and with the image term (`audio_term_settings`) on the same episodes: AUC, mean
    summed reward of successes and failures, successes among the 10 best-paid."""
    from ucmr_policy.rewards.multimodal import MultimodalReward

    success = np.array([e["success"] for e in episodes])
    rows = []
    for terms, cand in audio_term_settings(tcfg.reward):
        totals = episode_rewards(MultimodalReward(bank, cand), episodes)
        listening = cand.audio_term == "listening"
        rows.append({
            "terms": terms, "audio_term": cand.audio_term if cand.variant != "image" else None,
            "listening_target": cand.listening_target if listening else None, "alignment": cand.alignment,
            "pour_out_penalty": cand.pour_out_penalty if listening else None,
            "gamma_audio": cand.weights[0], "gamma_image": cand.weights[1], "auc": auc(totals, success),
            "mean_reward_success": _mean(totals[success]), "mean_reward_failure": _mean(totals[~success]),
            "successes_among_top_10": int(success[np.argsort(-totals)[:10]].sum()),
        })  # fmt: skip
    return rows


def heard_fill_error(episodes: list[dict], cup: str) -> dict:
    """How far the listener's last-step fill (ml in `cup`) was from the simulator's in-cup volume over
    these episodes (truth, for this analysis only): median and 90th percentile of the absolute error."""
    from ucmr_policy.rewards.listening import CupGeometry

    capacity = CupGeometry.of(cup).capacity_ml
    error = np.abs(np.array([e["heard_fill"][-1] * capacity - e["in_target_ml"] for e in episodes]))
    return {"median_abs_error_ml": _round(np.median(error)), "p90_abs_error_ml": _round(np.quantile(error, 0.9)),
            "episodes": len(error)}  # fmt: skip


def last_image_similarity(tcfg, bank, episodes: list[dict]) -> np.ndarray:
    """Each episode's last-step image similarity to the demos under the configured reward's image term."""
    from ucmr_policy.rewards.multimodal import MultimodalReward

    reward = MultimodalReward(bank, dataclasses.replace(tcfg.reward, variant="image", audio_term="formants"))
    feats = torch.stack([e["features"][-1] for e in episodes])
    forms = np.stack([e["formants"][-1] for e in episodes])
    _, parts = reward(feats, forms, np.array([len(e["features"]) for e in episodes]))
    return parts["image_sim"].numpy()


def own_success_signal(tcfg, bank, episodes: list[dict]) -> dict:
    """ACGD's success signal from its own reward: "last image similarity >= threshold". The threshold
    with the best balanced accuracy against the simulator's verdict on these *validation* episodes
    (truth used to choose a hyperparameter, as a learning rate is chosen; ACGD never reads it)."""
    sims = last_image_similarity(tcfg, bank, episodes)
    success = np.array([e["success"] for e in episodes])
    best = (-1.0, 0.0, 0.0, 0.0)
    for threshold in np.unique(np.round(sims, 3)):
        said = sims >= threshold
        tpr = float(said[success].mean()) if success.any() else 0.0
        tnr = float((~said[~success]).mean()) if (~success).any() else 0.0
        if (tpr + tnr) / 2 > best[0]:
            best = ((tpr + tnr) / 2, round(float(threshold), 3), tpr, tnr)
    return {
        "threshold": best[1], "balanced_accuracy": round(best[0], 4), "true_positive_rate": round(best[2], 4),
        "true_negative_rate": round(best[3], 4), "auc": auc(sims, success),
        "mean_success": _mean(sims[success]), "mean_failure": _mean(sims[~success]),
    }  # fmt: skip


def tilt_biased_sequences(rng: np.random.Generator, count: int) -> list[list[int]]:
    """Random macro sequences that tilt and untilt more often than they move (the random part of a landscape)."""
    probs = np.full(len(MACRO_ACTIONS), 0.1)
    probs[TILT], probs[UNTILT] = 0.35, 0.2
    probs /= probs.sum()
    return [rng.choice(len(MACRO_ACTIONS), size=EPISODE_MACRO_STEPS, p=probs).tolist() for _ in range(count)]


def run(cfg: RewardLandscapeConfig, argv: list[str] | None = None) -> dict:
    from recipes.train_policy import build_demo_bank, build_policy, make_vector_env
    from ucmr_policy.rl.train import PolicyTrainConfig

    torch.set_num_threads(1)
    tcfg = cli.parse_config(
        PolicyTrainConfig,
        [
            f"--config_path={cfg.train_config}",
            f"--encoder_path={cfg.encoder_path}",
            f"--dataset.root={cfg.dataset_root}",
            *cfg.train_overrides,
        ],
    )
    policy = build_policy(cfg.encoder_path)
    envs = make_vector_env(tcfg.env, tcfg.max_steps)
    rng = np.random.default_rng(cfg.seed)
    fixed = [s for s in grammar() for _ in range(cfg.seeds_per_sequence)]
    fixed_seeds = [VALIDATION_SEED_START + i % cfg.seeds_per_sequence for i in range(len(fixed))]
    rand = tilt_biased_sequences(rng, cfg.random_episodes)
    rand += [rng.integers(len(MACRO_ACTIONS), size=EPISODE_MACRO_STEPS).tolist() for _ in range(cfg.uniform_episodes)]
    rand_seeds = [VALIDATION_SEED_START + i for i in range(len(rand))]
    target_ml = float(envs.get_attr("target_ml")[0])
    try:
        searched, searched_seeds = [], []
        if cfg.solvability:  # read first: a wrong report fails before any episode is played
            searched, searched_seeds = searched_successes(cfg.solvability, tcfg.env.task, target_ml)
        sr, cup = tcfg.env.sample_rate, tcfg.env.cup
        fixed_eps = play(envs, policy, sr, fixed_seeds, sequences=fixed, cup=cup)
        random_eps = play(envs, policy, sr, rand_seeds, sequences=rand, cup=cup)
        searched_eps = play(envs, policy, sr, searched_seeds, sequences=searched, cup=cup) if searched else []
        everything = fixed_eps + random_eps + searched_eps
        # The demos' features through this encoder, once, and their resonance (the listening rows)
        bank = build_demo_bank(tcfg, policy.features, with_resonance=True)
        trained = policy_rows(tcfg, bank, policy, envs, cfg, everything) if cfg.policies else []
    finally:
        envs.close()
    table = score_rewards(tcfg, bank, everything)
    summary = {
        "command": cli.command_line("ucmr-reward-landscape", argv),
        "task": tcfg.env.task,
        "target_ml": target_ml,
        "encoder_path": cfg.encoder_path,
        "encoder_fingerprint": saved_weights_fingerprint(cfg.encoder_path),  # the build its cosines are on
        "random_success": f"{sum(e['success'] for e in random_eps)}/{len(random_eps)}",
        "searched": [
            {k: e[k] for k in ("sequence", "seed", "success", "in_target_ml", "spilled_ml")} for e in searched_eps
        ],  # fmt: skip
        "fixed_success_by_sequence": {
            str(s): f"{sum(e['success'] for e in fixed_eps if e['sequence'] == s)}/{cfg.seeds_per_sequence}"
            for s in grammar()
        },
        "rewards": table,
        "trained_policies": trained,
        "own_success_signal": own_success_signal(tcfg, bank, everything),
        "variants": score_variants(tcfg, bank, everything),
        "audio_terms": score_audio_terms(tcfg, bank, everything),
        "heard_fill_error": heard_fill_error(everything, tcfg.env.cup),
        "episodes": [
            {k: e[k] for k in ("sequence", "seed", "success", "in_target_ml", "spilled_ml")} for e in everything
        ],
    }
    return cli.write_result(summary, cfg.out, markdown)


def markdown(summary: dict) -> str:
    lines = [
        f"# Reward landscape of the macro-action task ({summary.get('task', 'water')}{target_label(summary)}, "
        "default cup, validation seeds)",
        "",
        f"`{summary['command']}`", "",
        *_build_lines(summary),
        f"Random sequences (tilt-biased, then uniform): {summary['random_success']} successful.", "",
        "| fixed sequence (0..5 = " + " ".join(MACRO_ACTIONS) + ") | successes |", "|---|--:|",
        *[f"| {s} | {v} |" for s, v in summary["fixed_success_by_sequence"].items()], "",
        *_searched_lines(summary.get("searched")),
        "Reward settings, most successes among the 10 best-rewarded episodes first, then AUC (the chance",
        "that a successful episode out-scores a failed one):", "",
        "| alignment | window | center_image | combine | gamma_audio | AUC | mean reward success | failure "
        "| successes in top 10 |",
        "|---|--:|---|---|--:|--:|--:|--:|--:|",
        *[f"| {r['alignment']} | {r['window']} | {r['center_image']} | {r['combine']} | {r['gamma_audio']} | "
          f"{r['auc']} | {r['mean_reward_success']} | {r['mean_reward_failure']} | {r['successes_among_top_10']} |"
          for r in summary["rewards"]],
    ]  # fmt: skip
    if summary.get("trained_policies"):
        lines += [
            "", "Trained policies, greedy, on validation seeds, under the policy config's reward (summed over the",
            "episode) beside the best-paid success and failure among the sequences above:", "",
            "| run | successes | in target ml | mean reward | most common sequence | best success | best failure |",
            "|---|--:|--:|--:|---|--:|--:|",
            *[f"| {r['run']} | {r['successes']} | {r['mean_in_target_ml']} | {r['mean_reward']} | "
              f"{r['most_common_sequence']} ({r['most_common_count']}x) | {r['best_success_reward']} | "
              f"{r['best_failure_reward']} |" for r in summary["trained_policies"]],
        ]  # fmt: skip
    if summary.get("variants"):
        lines += [
            "", "The policy config's reward and its single-modal variants (Table III), same episodes:", "",
            "| variant | AUC | mean reward success | failure | successes in top 10 |", "|---|--:|--:|--:|--:|",
            *[f"| {v} | {r['auc']} | {r['mean_reward_success']} | {r['mean_reward_failure']} | "
              f"{r['successes_among_top_10']} |" for v, r in summary["variants"].items()],
        ]  # fmt: skip
    if summary.get("audio_terms"):
        lines += [
            "", "Each term alone and with the image term (the policy config's reward otherwise), same episodes; the",
            "listening term (`reward.audio_term=listening`) over its target, alignment and pour-out penalty:", "",
            "| terms | listening target | alignment | pour-out penalty | AUC | mean reward success | failure "
            "| successes in top 10 |", "|---|---|---|--:|--:|--:|--:|--:|",
            *[f"| {r['terms']} | {r['listening_target'] or '-'} | {r['alignment']} | "
              f"{'-' if r['pour_out_penalty'] is None else r['pour_out_penalty']} | {r['auc']} | "
              f"{r['mean_reward_success']} | {r['mean_reward_failure']} | {r['successes_among_top_10']} |"
              for r in summary["audio_terms"]],
        ]  # fmt: skip
    if summary.get("heard_fill_error"):
        h = summary["heard_fill_error"]
        lines += [
            "", "The listener's fill at each episode's last step against the simulator's in-cup volume "
            f"({h['episodes']} episodes): median absolute error {h['median_abs_error_ml']} ml, "
            f"90th percentile {h['p90_abs_error_ml']} ml.",
        ]  # fmt: skip
    if summary.get("own_success_signal"):
        o = summary["own_success_signal"]
        lines += [
            "", "ACGD's success signal from its own reward (last step's image similarity to the demos >= threshold),",
            "threshold with the best balanced accuracy against the simulator's verdict on these validation episodes:",
            "", "| threshold | balanced accuracy | true positive rate | true negative rate | AUC | mean success "
            "| mean failure |", "|--:|--:|--:|--:|--:|--:|--:|",
            f"| {o['threshold']:.3f} | {o['balanced_accuracy']} | {o['true_positive_rate']} "
            f"| {o['true_negative_rate']} | {o['auc']} | {o['mean_success']} | {o['mean_failure']} |",
        ]  # fmt: skip
    return "\n".join(lines) + "\n"


def _build_lines(summary: dict) -> list[str]:
    """The encoder build its cosines are on (reports from before builds were recorded name none)."""
    build = summary.get("encoder_fingerprint")
    return [f"Encoder build: weights {build[:12]}.", ""] if build else []


def target_label(summary: dict) -> str:
    """ " to <target> ml" for a landscape of the quantitative task (whose target is what its episodes are
    scored on), else nothing."""
    quantitative = summary.get("task") == "quantitative" and summary.get("target_ml")
    return f" to {summary['target_ml']:g} ml" if quantitative else ""


def _searched_lines(searched: list[dict] | None) -> list[str]:
    if not searched:
        return []
    return ["Beam-search successes (`--solvability`), played again from their own start seeds and scored with "
            "the episodes above:", "", "| sequence | seed | success | in target ml | spilled ml |",
            "|---|--:|---|--:|--:|",
            *[f"| {e['sequence']} | {e['seed']} | {e['success']} | {e['in_target_ml']:.1f} | {e['spilled_ml']:.1f} |"
              for e in searched], ""]  # fmt: skip


def _mean(values) -> float | None:
    return round(float(np.mean(values)), 3) if len(values) else None


def _round(value) -> float:
    return round(float(value), 2)


def _max(values) -> float | None:
    return round(float(np.max(values)), 3) if len(values) else None


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(RewardLandscapeConfig, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
