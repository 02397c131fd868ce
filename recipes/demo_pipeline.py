"""`make demo` pipeline step: encoder -> policy -> evaluation on the demo dataset, at a tiny scale.

    python -m recipes.demo_pipeline --data outputs/demo/data/datasets/water --out outputs/demo/pipeline

The same commands as the full-scale recipes with tiny budgets (a few encoder epochs, 160 training
episodes), so the whole path runs in minutes: it shows the pieces fit, not a trained robot. Prints
the success table of the policy beside a random policy and the scripted demonstrator.
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import argparse
import json
import shlex
import sys
from pathlib import Path

ENCODER_ARGS = ["--con.epochs=2", "--crom.epochs=4", "--progress=false", "--num_threads=2"]
POLICY_ARGS = [
    "--episodes=160",
    "--eval.every_episodes=80",
    "--eval.episodes=16",
    "--self_bc.start_episode=80",
    "--self_bc.min_pool=100",
    "--progress=false",
]


def main(argv: list[str] | None = None) -> dict:
    from recipes import train_encoder, train_policy
    from recipes.eval_policy import EvalPolicyConfig, PolicyPath
    from recipes.eval_policy import run as run_eval
    from ucmr_policy.rl.train import CHECKPOINT_DIR, POLICY_DIR, PolicyTrainConfig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="outputs/demo/data/datasets/water")
    parser.add_argument("--out", type=Path, default=Path("outputs/demo/pipeline"))
    parser.add_argument("--test_episodes", type=int, default=16)
    args = parser.parse_args(argv)

    enc_cfg = cli.parse_config(
        train_encoder.TrainEncoderConfig,
        ["--config_path=recipes/configs/encoder_cpu.yaml", f"--dataset.root={args.data}",
         f"--output_dir={args.out / 'encoder_run'}", *ENCODER_ARGS],
    )  # fmt: skip
    encoder_metrics = train_encoder.run(enc_cfg)
    pol_cfg = cli.parse_config(
        PolicyTrainConfig,
        ["--config_path=recipes/configs/policy_cpu.yaml", f"--encoder_path={args.out / 'encoder_run' / 'encoder'}",
         f"--dataset.root={args.data}", f"--output_dir={args.out / 'policy_run'}", *POLICY_ARGS],
    )  # fmt: skip
    train_policy.train(pol_cfg)
    eval_cfg = EvalPolicyConfig(
        policy=PolicyPath(str(args.out / "policy_run" / CHECKPOINT_DIR / POLICY_DIR)),
        env=pol_cfg.env,
        n_episodes=args.test_episodes,
        out=str(args.out / "eval"),
    )
    report = run_eval(eval_cfg, command="python -m recipes.demo_pipeline " + shlex.join(argv or sys.argv[1:]))
    print((args.out / "eval.md").read_text())
    result = {
        "encoder_heldout_acc": encoder_metrics.get("heldout_acc_unmixed"),
        **{f"{k}_success_rate": v["success_rate"] for k, v in report["rows"].items()},
        "report": str(args.out / "eval.md"),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
