"""The Self-BC ablation on PourWater-v0 (paper Table II, Fig. 6) at one scale, from one command.

    ucmr-policy-results --config_path recipes/configs/policy_results_cpu.yaml \
        --encoder_path outputs/encoder_cpu/encoder --dataset.root outputs/datasets/cpu/water

Trains every (variant, seed) with `ucmr-train-policy` (`parallel` at a time, each resumable: rerun
the command after a kill), their validation curves on *monitor* seeds, then evaluates each *final*
policy on `n_test_episodes` *report* seeds (docs/protocol.md: no choice is made on either), and writes
`<out>.json`, `<out>.md` and `<out>.png` (validation success over training, mean +- sample std over seeds).
The headline is the final policy's test success, mean +- sample std over training seeds; the best validation
success during training (what the paper reports) and the episodes needed to reach 80 % are beside it.
A random policy and the scripted robot demonstrator on the same test seeds are the floor and ceiling.
One final policy is also run through `lerobot-eval` to check that both evaluations agree.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import dataclasses
import json
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from recipes.report_looks import record_report_look
from recipes.stats import pm as _pm
from recipes.stats import seeds_label
from ucmr_policy.constants import MONITOR_SEEDS, REPORT_SEEDS
from ucmr_policy.rl.train import CHECKPOINT_DIR, METRICS_FILE, POLICY_DIR, TRAIN_SEED_BASE

# A variant is "<method prefix><self_bc | no_self_bc>": the method's flags, then Self-BC on or off.
METHOD_FLAGS = {
    "": [],  # ours: the configured multimodal reward
    "gaifo_": ["--method=gaifo"],
    # ACGD gets image representations only (paper §4.2), and no actions (it never had any here)
    "acgd_": ["--method=acgd", "--reward.variant=image"],
    # ours with one modality of Eq. 4 (Table III)
    "image_reward_": ["--reward.variant=image"],
    "audio_reward_": ["--reward.variant=audio"],
    # ours with the listening audio term instead of Eq. 4's formant cosine (docs/policy.md; issue 29)
    "listening_reward_": ["--reward.audio_term=listening"],
}
SELF_BC = {"self_bc": "true", "no_self_bc": "false"}
VARIANTS = {
    prefix + bc: [*flags, f"--self_bc.enabled={on}"]
    for prefix, flags in METHOD_FLAGS.items()
    for bc, on in SELF_BC.items()
}
# Table II, pouring water, UCMR encoder: best success %
PAPER_BEST = {
    "self_bc": 86.73, "no_self_bc": 69.39, "acgd_self_bc": 66.32, "acgd_no_self_bc": 43.87,
    "gaifo_self_bc": 19.39, "gaifo_no_self_bc": 16.22,
}  # fmt: skip
PAPER_SINGLE_MODAL = 64.24  # Table III: "our method with single modal reward" (which modality is not said)
PAPER_BEST |= {"image_reward_self_bc": PAPER_SINGLE_MODAL, "audio_reward_self_bc": PAPER_SINGLE_MODAL}
PAPER_GENERALIZATION = {"self_bc": 85.71, "acgd_self_bc": 65.98, "gaifo_self_bc": 18.56}  # Table II


@dataclass
class PolicyResultsConfig:
    train_config: str = "recipes/configs/policy_cpu.yaml"
    encoder_path: str | None = None
    dataset_root: str | None = None
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])
    variants: list[str] = field(default_factory=lambda: ["self_bc", "no_self_bc"])  # ours; VARIANTS has all
    train_overrides: list[str] = field(default_factory=list)  # extra ucmr-train-policy flags, e.g. --ppo.lr=3e-4
    runs_dir: str = "outputs/policy_cpu/results"
    parallel: int = 2
    n_test_episodes: int = 100
    test_seed_start: int = REPORT_SEEDS.start  # the final policies' episodes: report seeds
    monitor_seed_start: int = MONITOR_SEEDS.start  # the runs' validation curves ("best during training")
    success_goal: float = 0.8  # "episodes needed to reach 80 %" (validation success)
    lerobot_eval_check: bool = True
    out: str = "results/policy_cpu_water"
    title: str = "Self-BC ablation, PourWater-v0, default cup"
    # The generalization test (paper Table II): the final policies of the variants with Self-BC also
    # on these cups, which training never showed them.
    generalization_cups: list[str] = field(default_factory=list)
    paper_best: dict[str, float] = field(default_factory=lambda: dict(PAPER_BEST))  # shown beside ours

    def __post_init__(self) -> None:
        problems = []
        if not self.encoder_path or not self.dataset_root:
            problems.append("--encoder_path and --dataset_root are required")
        bad = [v for v in self.variants if v not in VARIANTS]
        if bad:
            problems.append(f"variants must be a subset of {list(VARIANTS)}, got {bad}")
        if self.parallel < 1 or self.n_test_episodes < 1 or not self.seeds:
            problems.append("parallel and n_test_episodes must be >= 1 and seeds non-empty")
        elif not REPORT_SEEDS.holds(self.test_seed_start, self.n_test_episodes):
            problems.append(
                f"test seeds {self.test_seed_start}+{self.n_test_episodes} are not all {REPORT_SEEDS!r} seeds"
            )
        if self.monitor_seed_start not in MONITOR_SEEDS:
            problems.append(f"monitor_seed_start {self.monitor_seed_start} is not a {MONITOR_SEEDS!r} seed")
        if any(o.startswith("--eval.seed_start") for o in self.train_overrides):
            problems.append("set the runs' validation seeds with monitor_seed_start, not --eval.seed_start")
        if problems:
            raise ValueError("; ".join(problems))


def run_dir(cfg: PolicyResultsConfig, variant: str, seed: int) -> Path:
    return Path(cfg.runs_dir) / variant / f"seed{seed}"


def train_command(cfg: PolicyResultsConfig, variant: str, seed: int) -> list[str]:
    return [
        str(Path(sys.executable).parent / "ucmr-train-policy"),
        f"--config_path={cfg.train_config}",
        f"--encoder_path={cfg.encoder_path}",
        f"--dataset.root={cfg.dataset_root}",
        f"--seed={seed}",
        *VARIANTS[variant],
        f"--eval.seed_start={cfg.monitor_seed_start}",
        f"--output_dir={run_dir(cfg, variant, seed)}",
        "--progress=false",
        *cfg.train_overrides,
    ]


def train_all(cfg: PolicyResultsConfig) -> None:
    """Every run, `parallel` at a time; a finished run returns at once when rerun (it resumes at the end)."""
    jobs = [(v, s) for s in cfg.seeds for v in cfg.variants]
    running: list[tuple[tuple[str, int], subprocess.Popen]] = []
    failed = []
    while jobs or running:
        while jobs and len(running) < cfg.parallel:
            v, s = jobs.pop(0)
            log = run_dir(cfg, v, s).with_suffix(".log")
            log.parent.mkdir(parents=True, exist_ok=True)
            with open(log, "a") as fh:
                running.append(
                    ((v, s), subprocess.Popen(train_command(cfg, v, s), stdout=fh, stderr=subprocess.STDOUT))
                )
            print(f"training {v} seed {s} (log {log})", flush=True)
        for item in list(running):
            (v, s), proc = item
            if proc.poll() is not None:
                running.remove(item)
                if proc.returncode != 0:
                    failed.append(f"{v} seed {s} (rc {proc.returncode}, see {run_dir(cfg, v, s).with_suffix('.log')})")
        if running:
            time.sleep(2)
    if failed:
        raise RuntimeError("training failed: " + "; ".join(failed))


def history_of(path: Path) -> list[dict]:
    return json.loads((path / CHECKPOINT_DIR / "state.json").read_text())["history"]


def episodes_to_reach(history: list[dict], goal: float) -> int | None:
    return next((h["episodes"] for h in history if h["success_rate"] >= goal), None)


def has_self_bc(variant: str) -> bool:
    return variant.endswith("self_bc") and not variant.endswith("no_self_bc")


# What the last training iteration says about how a method's learning went (where the method logs it).
DIAGNOSTICS = ("reward_mean", "disc_expert_acc", "disc_agent_acc", "difficulty", "demo_start_share", "pool_size")


def metrics_rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in (path / METRICS_FILE).read_text().splitlines() if line]


def train_seconds(rows: list[dict]) -> float:
    """Wall seconds a run's iterations took (its metrics rows, summed over its calls; validation included)."""
    return round(sum(r.get("iteration_s", 0.0) for r in rows), 1)


def last_iteration(rows: list[dict]) -> dict:
    return {k: rows[-1][k] for k in DIAGNOSTICS if k in rows[-1]}


def evaluate_runs(cfg: PolicyResultsConfig) -> dict:
    from recipes.eval_policy import EvalPolicyConfig, PolicyPath
    from recipes.eval_policy import run as run_eval

    env = parse_train_config(cfg).env

    def test(path: Path, cup: str, name: str) -> dict:
        """The final policy on the test seeds with this cup (cached next to the run)."""
        out = path / name
        if out.with_suffix(".json").exists():
            report = json.loads(out.with_suffix(".json").read_text())
        else:
            ecfg = EvalPolicyConfig(
                policy=PolicyPath(str(path / CHECKPOINT_DIR / POLICY_DIR)),
                env=dataclasses.replace(env, cup=cup),
                n_episodes=cfg.n_test_episodes,
                split="report",
                seed_start=cfg.test_seed_start,
                rows=["policy"],
                out=str(out),
            )
            report = run_eval(ecfg, command="python -m recipes.policy_results (final-policy test)")
        return _summary(report["rows"]["policy"])

    runs: dict[str, list[dict]] = {}
    for v in cfg.variants:
        for s in cfg.seeds:
            path = run_dir(cfg, v, s)
            hist, metrics = history_of(path), metrics_rows(path)
            row = {
                "seed": s,
                "test": test(path, env.cup, "test_eval"),
                "best_val_success": max((h["success_rate"] for h in hist), default=float("nan")),
                "final_val_success": hist[-1]["success_rate"] if hist else float("nan"),
                "episodes_to_goal": episodes_to_reach(hist, cfg.success_goal),
                "train_s": train_seconds(metrics),
                "last_iteration": last_iteration(metrics),
                "history": hist,
            }
            if has_self_bc(v) and cfg.generalization_cups:
                row["test_other_cups"] = {c: test(path, c, f"test_eval_{c}") for c in cfg.generalization_cups}
            runs.setdefault(v, []).append(row)
    floor_cfg = EvalPolicyConfig(
        env=env, n_episodes=cfg.n_test_episodes, split="report", seed_start=cfg.test_seed_start,
        rows=["random", "scripted"],
        out=str(Path(cfg.runs_dir) / "floor_ceiling"),
    )  # fmt: skip
    floor = run_eval(floor_cfg, command="python -m recipes.policy_results (floor and ceiling rows)")
    return {"runs": runs, "floor_ceiling": {k: _summary(r) for k, r in floor["rows"].items()}}


ML_KEYS = ("in_target_ml", "spilled_ml")  # where the water went


def _summary(row: dict) -> dict:
    return {k: row[k] for k in ("success_rate", "in_target_ml", "spilled_ml")}


def lerobot_eval_check(cfg: PolicyResultsConfig, ours: dict) -> dict:
    """The first run's final policy through `lerobot-eval` on the same seeds: success rates must agree."""
    from recipes.eval_policy import lerobot_eval_command, lerobot_eval_successes

    env = parse_train_config(cfg).env
    v, s = cfg.variants[0], cfg.seeds[0]
    path = run_dir(cfg, v, s)
    out = path / "lerobot_eval"
    cmd = lerobot_eval_command(path / CHECKPOINT_DIR / POLICY_DIR, env, cfg.n_test_episodes, out, cfg.test_seed_start)
    if not (out / "eval_info.json").exists():
        subprocess.run(cmd, check=True, capture_output=True)
    theirs = lerobot_eval_successes(out)
    mine = json.loads((path / "test_eval.json").read_text())["rows"]["policy"]["per_episode"]
    agree = sum(a == b["success"] for a, b in zip(theirs, mine, strict=True))
    return {
        "run": f"{v}/seed{s}",
        "command": shlex.join(cmd),
        "lerobot_eval_success_rate": float(np.mean(theirs)),
        "ucmr_eval_success_rate": float(np.mean([e["success"] for e in mine])),
        "episodes_agreeing": f"{agree}/{len(mine)}",
    }


# Where a method's numbers come from, said under every table that has it.
METHOD_NOTES = {
    "gaifo_": "GAIfO: reward -log(1 - D(phi(s), phi(s'))) from a discriminator trained alongside PPO on the "
    "agent's vs the successful human demos' encoder-feature transitions (no audio).",
    "acgd_": "ACGD: episodes start along the successful human demos where its curriculum says; its reward is "
    "the image term only; its success signal is its own reward's (last step's image similarity >= "
    "curriculum.success_image_sim), never the simulator's success flag.",
}


def method_of(variant: str) -> str:
    return next((p for p in METHOD_FLAGS if p and variant.startswith(p)), "")


def train_configs(cfg: PolicyResultsConfig) -> dict[str, dict]:
    """Each variant's training config as it decides the numbers (paths, seed and output dir aside)."""
    from recipes.train_policy import PolicyTrainConfig

    out = {}
    for v in cfg.variants:
        flags = [f for f in train_command(cfg, v, 0)[1:] if not f.startswith("--progress")]
        d = json.loads(json.dumps(cli.parse_config(PolicyTrainConfig, flags).computing_fields(), default=str))
        for name in ("encoder_path", "dataset", "seed"):
            d.pop(name)
        out[v] = d
    return out


def seed_ranges(cfg: PolicyResultsConfig) -> dict:
    """Which seeds each part of the result played (docs/protocol.md), first and last."""
    train = parse_train_config(cfg)
    return {
        "training": [
            TRAIN_SEED_BASE * (min(cfg.seeds) + 1),
            TRAIN_SEED_BASE * (max(cfg.seeds) + 1) + train.episodes - 1,
        ],
        "monitor": [cfg.monitor_seed_start, cfg.monitor_seed_start + train.eval.episodes - 1],
        "report": [cfg.test_seed_start, cfg.test_seed_start + cfg.n_test_episodes - 1],
    }


def parse_train_config(cfg: PolicyResultsConfig):
    """The training config the runs use (variant flags aside), as `ucmr-train-policy` parses it."""
    from recipes.train_policy import PolicyTrainConfig

    flags = [f"--config_path={cfg.train_config}", f"--eval.seed_start={cfg.monitor_seed_start}", *cfg.train_overrides]
    return cli.parse_config(PolicyTrainConfig, flags)


def protocol(cfg: PolicyResultsConfig) -> dict:
    """What the JSON's numbers mean and what produced them (`markdown` reads nothing else)."""
    return {
        "title": cfg.title,
        "seeds": list(cfg.seeds),
        "n_test_episodes": cfg.n_test_episodes,
        "test_seed_start": cfg.test_seed_start,
        "seed_ranges": seed_ranges(cfg),
        "success_goal": cfg.success_goal,
        "generalization_cups": list(cfg.generalization_cups),
        "paper_best": dict(cfg.paper_best),
        "train_configs": train_configs(cfg),
    }


def write(
    cfg: PolicyResultsConfig, results: dict, argv: list[str], command: str | None = None, extra: dict | None = None
) -> dict:
    """`<out>.json`, `.md` and `.png`; `command` (default: this recipe with `argv`) and `extra` go into the JSON."""
    command = command or cli.command_line("ucmr-policy-results", argv)
    looks = {"report_looks": record_report_look(cfg.out)}
    results = cli.write_result(
        {"command": command, **protocol(cfg), **looks, **results, **(extra or {})}, cfg.out, markdown
    )
    plot_curves(results, Path(cfg.out).with_suffix(".png"))
    return results


def episodes_line(results: dict) -> str:
    """Which episodes the table's columns come from (results made before the seed protocol: its test seeds)."""
    label = f"{seeds_label(len(runs) for runs in results['runs'].values())} (training seeds {results['seeds']})"
    if "seed_ranges" not in results:
        return (
            f"Final policy: success on {results['n_test_episodes']} test episodes "
            f"(seeds {results['test_seed_start']}+); {label}. "
            "Best: the best validation success seen during training (what the paper reports)."
        )
    report, monitor = results["seed_ranges"]["report"], results["seed_ranges"]["monitor"]
    return (
        f"Final policy: success on {results['n_test_episodes']} report episodes (seeds {report[0]}-{report[1]}, "
        f"look {results['report_looks']} at them); {label}. Best: the best success on the monitor episodes "
        f"(seeds {monitor[0]}-{monitor[1]}) seen during training (what the paper reports); no choice was made "
        "on either (docs/protocol.md)."
    )


def markdown(results: dict) -> str:
    """The table of one results JSON (a pure function of it: the committed markdown is regenerated from it)."""
    lines = [
        f"# {results['title']}",
        "",
        f"`{results['command']}`",
        "",
        episodes_line(results),
        "",
        f"| variant | final success % (test) | in target ml | spilled ml | best val success % | episodes to "
        f"{100 * results['success_goal']:.0f} % | paper best % |",
        "|---|--:|--:|--:|--:|--:|--:|",
    ]
    for v, runs in results["runs"].items():
        reached = [r["episodes_to_goal"] for r in runs]
        reach = f"{sum(x is not None for x in reached)}/{len(runs)} runs"
        if any(x is not None for x in reached):
            reach += f", median {int(np.median([x for x in reached if x is not None]))}"
        test = [r["test"] for r in runs]
        lines.append(
            f"| {v} | {_pm([t['success_rate'] for t in test])} | {_pm([t['in_target_ml'] for t in test], 1)} | "
            f"{_pm([t['spilled_ml'] for t in test], 1)} | {_pm([r['best_val_success'] for r in runs])} | {reach} "
            f"| {results.get('paper_best', PAPER_BEST).get(v, '')} |"
        )
    for name, row in results["floor_ceiling"].items():
        lines.append(
            f"| {name} | {100 * row['success_rate']:.1f} | {row['in_target_ml']:.1f} | {row['spilled_ml']:.1f} | | | |"
        )
    cups = results.get("generalization_cups") or []
    general = {v: runs for v, runs in results["runs"].items() if all("test_other_cups" in r for r in runs)}
    if cups and general:
        lines += [
            "",
            "Generalization: the final policies of the Self-BC variants on cups training never showed, same test "
            "seeds (paper: both new cups together):",
            "",
            "| variant | cup | success % | in target ml | spilled ml | paper best % (both new cups) |",
            "|---|---|--:|--:|--:|--:|",
        ]
        for v, runs in general.items():
            for c in cups:
                tests = [r["test_other_cups"][c] for r in runs]
                cells = [_pm([t["success_rate"] for t in tests]), *(_pm([t[k] for t in tests], 1) for k in ML_KEYS)]
                lines.append(f"| {v} | {c} | " + " | ".join(cells) + f" | {PAPER_GENERALIZATION.get(v, '')} |")
    diagnosed = {v: runs for v, runs in results["runs"].items() if all(r.get("last_iteration") for r in runs)}
    if diagnosed:
        lines += ["", "Last training iteration, mean over seeds (what the method's own signals ended at):", ""]
        for v, runs in diagnosed.items():
            keys = [k for k in DIAGNOSTICS if all(k in r["last_iteration"] for r in runs)]
            cells = [f"{k} {np.mean([r['last_iteration'][k] for r in runs]):.4g}" for k in keys]
            lines.append(f"- {v}: " + ", ".join(cells))
    if "lerobot_eval" in results:
        c = results["lerobot_eval"]
        lines += [
            "",
            f"lerobot-eval on {c['run']}: {100 * c['lerobot_eval_success_rate']:.1f} % vs ucmr-eval-policy "
            f"{100 * c['ucmr_eval_success_rate']:.1f} % ({c['episodes_agreeing']} episodes agree).",
        ]
    notes = {}
    for v in results["runs"]:
        m = method_of(v)
        if m in METHOD_NOTES:
            notes[m] = METHOD_NOTES[m]
            if m == "acgd_":
                notes[m] += f" Here {results['train_configs'][v]['curriculum']['success_image_sim']}."
    if notes:
        lines += ["", *notes.values()]
    return "\n".join(lines) + "\n"


def plot_curves(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for v, runs in results["runs"].items():
        episodes = [h["episodes"] for h in runs[0]["history"]]
        curves = np.array(
            [[h["success_rate"] for h in r["history"]] for r in runs if len(r["history"]) == len(episodes)]
        )
        if not len(curves):
            continue
        mean = 100 * curves.mean(0)
        std = 100 * curves.std(0, ddof=1) if len(curves) > 1 else np.zeros_like(mean)
        ax.plot(episodes, mean, label=f"{v} ({len(curves)} seeds)")
        ax.fill_between(episodes, mean - std, mean + std, alpha=0.2)
    ax.set_xlabel("training episodes")
    ax.set_ylabel("validation success %")
    ax.set_ylim(-2, 102)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def collect(cfg: PolicyResultsConfig) -> dict:
    """Train what is missing, test every final policy, and (optionally) check lerobot-eval agrees."""
    train_all(cfg)
    results = evaluate_runs(cfg)
    if cfg.lerobot_eval_check:
        results["lerobot_eval"] = lerobot_eval_check(cfg, results)
    return results


def run(cfg: PolicyResultsConfig, argv: list[str] | None = None) -> dict:
    argv = list(sys.argv[1:] if argv is None else argv)
    return write(cfg, collect(cfg), argv)


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(PolicyResultsConfig, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
