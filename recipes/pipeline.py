"""The whole policy pipeline as one timed command: collect -> encoder -> policy -> evaluation.

    ucmr-pipeline --scale cpu --out outputs/pipeline_cpu        # the committed configs
    ucmr-pipeline --scale tiny --data outputs/demo/data/datasets/water --out outputs/demo/pipeline

`cpu` and `paper` run the committed `recipes/configs/{data,encoder,policy}_<scale>.yaml` as they are
(the water task, one training seed) and evaluate the final policy on 100 test seeds; `tiny` (what
`make demo` runs) uses the CPU configs with tiny budgets (a few encoder epochs, 160 training
episodes, 16 test episodes) so the path runs in minutes: it shows the pieces fit, not a trained robot.
`--data` skips collection and uses an existing dataset. Every stage resumes where a killed run
stopped (each command checkpoints), so rerunning the same command finishes the pipeline. Writes
`<out>/timings.json` (wall seconds per stage of this run, and their sum, and the success rates),
`<out>/eval.md` (the evaluation beside a random policy and the scripted demonstrator) and
`<out>/pipeline.md` (timings.json rendered), and prints pipeline.md and the JSON.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import json
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

SCALES = ("tiny", "cpu", "paper")
TINY_ENCODER_ARGS = ["--con.epochs=2", "--crom.epochs=4", "--progress=false", "--num_threads=2"]
TINY_POLICY_ARGS = [
    "--episodes=160",
    "--eval.every_episodes=80",
    "--eval.episodes=16",
    "--self_bc.start_episode=80",
    "--self_bc.min_pool=100",
    "--progress=false",
]
TASK = "water"


def stage_args(scale: str) -> tuple[str, list[str], list[str], int]:
    """Config scale, extra encoder args, extra policy args and test episodes of a pipeline scale."""
    if scale == "tiny":
        return "cpu", TINY_ENCODER_ARGS, TINY_POLICY_ARGS, 16
    return scale, [], [], 100


@dataclass
class PipelineConfig:
    scale: str = "tiny"  # one of SCALES
    data: str | None = None  # an existing dataset (skips collection)
    out: str = "outputs/demo/pipeline"
    test_episodes: int | None = None  # default: the scale's

    def __post_init__(self):
        if self.scale not in SCALES:
            raise ValueError(f"--scale must be one of {', '.join(SCALES)}, not {self.scale!r}")


def run(cfg: PipelineConfig, argv: list[str] | None = None) -> dict:
    """Collect (unless --data), train the encoder and the policy, evaluate; write timings.json and pipeline.md."""
    from data_tools.collect import CollectConfig, collect_task
    from recipes import train_encoder, train_policy
    from recipes.eval_policy import EvalPolicyConfig, PolicyPath
    from recipes.eval_policy import run as run_eval
    from ucmr_policy.constants import MONITOR_SEEDS
    from ucmr_policy.rl.train import CHECKPOINT_DIR, POLICY_DIR, PolicyTrainConfig

    out = Path(cfg.out)
    config_scale, encoder_args, policy_args, test_episodes = stage_args(cfg.scale)
    configs = Path("recipes/configs")
    timings: dict[str, float] = {}

    def timed(name, fn):
        start = time.perf_counter()
        result = fn()
        timings[name] = round(time.perf_counter() - start, 1)
        return result

    data = cfg.data
    if data is None:
        collect_cfg = cli.parse_config(
            CollectConfig,
            [f"--config_path={configs / f'data_{config_scale}.yaml'}", f"--tasks=[{TASK}]",
             f"--root={out / 'datasets'}"],
        )  # fmt: skip
        data = timed("collect_s", lambda: collect_task(collect_cfg, TASK))["root"]
    enc_cfg = cli.parse_config(
        train_encoder.TrainEncoderConfig,
        [f"--config_path={configs / f'encoder_{config_scale}.yaml'}", f"--dataset.root={data}",
         f"--output_dir={out / 'encoder_run'}", *encoder_args],
    )  # fmt: skip
    encoder_metrics = timed("encoder_s", lambda: train_encoder.run(enc_cfg))
    pol_cfg = cli.parse_config(
        PolicyTrainConfig,
        [f"--config_path={configs / f'policy_{config_scale}.yaml'}",
         f"--encoder_path={out / 'encoder_run' / 'encoder'}", f"--dataset.root={data}",
         f"--output_dir={out / 'policy_run'}", f"--eval.seed_start={MONITOR_SEEDS.start}", *policy_args],
    )  # fmt: skip
    timed("policy_s", lambda: train_policy.train(pol_cfg))
    eval_cfg = EvalPolicyConfig(
        policy=PolicyPath(str(out / "policy_run" / CHECKPOINT_DIR / POLICY_DIR)),
        env=pol_cfg.env,
        n_episodes=cfg.test_episodes or test_episodes,
        out=str(out / "eval"),
    )
    command = "ucmr-pipeline " + shlex.join(argv if argv is not None else sys.argv[1:])
    report = timed("eval_s", lambda: run_eval(eval_cfg, command=command))
    timings["total_s"] = round(sum(timings.values()), 1)
    result = {
        "command": command,
        "scale": cfg.scale,
        "timings": timings,
        "encoder_heldout_acc": encoder_metrics.get("heldout_acc_unmixed"),
        **{f"{k}_success_rate": v["success_rate"] for k, v in report["rows"].items()},
        "report": str(out / "eval.md"),
    }
    (out / "timings.json").write_text(json.dumps(result, indent=1))
    (out / "pipeline.md").write_text(markdown(result))
    print((out / "pipeline.md").read_text())
    print(json.dumps(result))
    return result


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(PipelineConfig, lambda cfg: run(cfg, argv), argv)


def markdown(result: dict) -> str:
    """The success rate of each evaluated row, the encoder's held-out accuracy and the wall seconds of each
    stage: a pure function of timings.json (the evaluation's full table is its own report, `report`)."""
    rates = {k.removesuffix("_success_rate"): v for k, v in result.items() if k.endswith("_success_rate")}
    accuracy = result.get("encoder_heldout_acc")
    lines = [
        f"# The policy pipeline at {result['scale']} scale: collect, encoder, policy, evaluation",
        "",
        f"`{result['command']}`",
        "",
        "| row | success rate |",
        "|---|--:|",
        *[f"| {name} | {100 * rate:.1f} % |" for name, rate in rates.items()],
        "",
        f"Encoder held-out accuracy (unmixed clips): {'-' if accuracy is None else f'{100 * accuracy:.1f} %'}.",
        "",
        "Wall seconds per stage:",
        "",
        "| stage | s |",
        "|---|--:|",
        *[f"| {name.removesuffix('_s')} | {seconds} |" for name, seconds in result["timings"].items()],
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
