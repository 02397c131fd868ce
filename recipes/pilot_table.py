"""Validation curves of training pilots side by side: how a CPU-config choice was made.

    ucmr-pilot-table --runs '[outputs/policy_cpu/p4_ent05_s101, ...]' \
        --out results/policy_cpu_pilots

Reads each run's `train_config.json` and `metrics.jsonl` (what `ucmr-train-policy` writes) and
writes `<out>.md` / `<out>.json`: the settings that differ between the runs, the validation success
at every evaluation (validation seeds only; the test seeds are never looked at) and the policy's
entropy at the end. The runs are listed as given, so a committed table names its pilots.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import json
from dataclasses import dataclass, field
from pathlib import Path

SETTINGS = (
    "seed", "episodes", "rounds_per_iteration", "ppo.lr", "ppo.ent_coef", "ppo.anneal_lr", "self_bc.enabled",
    "reward.variant", "reward.alignment", "reward.window", "reward.audio_term", "reward.listening_target",
    "reward.pour_out_penalty", "reward.listening_scale",
    "actor_inputs", "env.task", "env.target_fraction",
)  # fmt: skip


@dataclass
class PilotTableConfig:
    runs: list[str] = field(default_factory=list)
    out: str = "results/policy_cpu_pilots"

    def __post_init__(self) -> None:
        missing = [r for r in self.runs if not (Path(r) / "metrics.jsonl").is_file()]
        if not self.runs or missing:
            raise ValueError(f"--runs must name training run dirs with a metrics.jsonl; missing: {missing or 'all'}")


def setting(config: dict, dotted: str):
    """A run's value of a dotted config key; None where its saved config lacks the key (made before it existed)."""
    value = config
    for key in dotted.split("."):
        if not isinstance(value, dict) or key not in value:
            return None
        value = value[key]
    return value


def summarise(run: str) -> dict:
    config = json.loads((Path(run) / "train_config.json").read_text())
    rows = [json.loads(line) for line in (Path(run) / "metrics.jsonl").read_text().splitlines() if line]
    curve = [(r["episodes"], r["val_success_rate"]) for r in rows if "val_success_rate" in r]
    last = next((r for r in reversed(rows) if "val_success_rate" in r), {})
    return {
        "run": run,
        "settings": {k: setting(config, k) for k in SETTINGS},
        "validation_success": curve,
        "final_entropy": rows[-1]["entropy"] if rows else None,
        # what the last validation's episodes did: ml in the cup and spilled (means; simulator truth, evaluation)
        "last_validation_ml": [last.get("val_in_target_ml"), last.get("val_spilled_ml")],
    }


def run(cfg: PilotTableConfig, argv: list[str] | None = None) -> dict:
    pilots = [summarise(r) for r in cfg.runs]
    varied = [k for k in SETTINGS if len({json.dumps(p["settings"][k]) for p in pilots}) > 1] or ["seed"]
    summary = {
        "command": cli.command_line("ucmr-pilot-table", argv),
        "varied": varied,
        "pilots": pilots,
    }
    return cli.write_result(summary, cfg.out, markdown)


def markdown(summary: dict) -> str:
    """The pilots' table: a pure function of the JSON `run` writes."""
    varied, pilots = summary["varied"], summary["pilots"]
    points = sorted({e for p in pilots for e, _ in p["validation_success"]})
    lines = [
        "# Training pilots: validation success over training", "", f"`{summary['command']}`", "",
        "| run | " + " | ".join(varied) + " | " + " | ".join(f"val @ {e}" for e in points)
        + " | final entropy | last validation: in cup / spilled ml |",
        "|---|" + "--:|" * (len(varied) + len(points) + 2),
    ]  # fmt: skip
    if any(p["settings"][k] is None for p in pilots for k in varied):
        lines[2:2] = [
            "None: the run's saved config has no such key (made before it existed, or a setting left at "
            "a default that runs only record when changed, as `reward.audio_term` = formants).",
            "",
        ]
    for p in pilots:
        curve = dict(p["validation_success"])
        cells = [f"{100 * curve[e]:.0f} %" if e in curve else "" for e in points]
        entropy = "" if p["final_entropy"] is None else f"{p['final_entropy']:.2f}"
        ml = p.get("last_validation_ml") or [None, None]
        poured = "" if None in ml else f"{ml[0]:.1f} / {ml[1]:.1f}"
        lines.append(
            f"| {p['run']} | " + " | ".join(str(p["settings"][k]) for k in varied) + " | " + " | ".join(cells)
            + f" | {entropy} | {poured} |"
        )  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(PilotTableConfig, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
