"""`make demo` data step: collect a small water dataset and write its inspect PNGs.

    ucmr-demo-data --out outputs/demo/data

Shows the whole data path in minutes on a laptop CPU: simulated human demonstrations (a
success, a spill, an overpour), robot exploration and empty-handed waving -> a LeRobot v3 dataset
with audio windows, formants and unsupervised labels -> summary.md and one PNG per episode (frames
over a spectrogram with the labeler's and the simulator's label bands) -> the Hub card a push would
upload (dry run, no network).
"""

from __future__ import annotations

from data_tools import cli

# isort: split

import json
from dataclasses import dataclass
from pathlib import Path


@dataclass
class DemoDataConfig:
    out: str = "outputs/demo/data"
    demos: int = 3
    image_size: int = 64


def run(args: DemoDataConfig) -> dict:
    """Collect the small water dataset, inspect it, preview its Hub card; print and return a summary."""
    from data_tools.collect import CollectConfig, collect_task
    from data_tools.hub import PushConfig, push
    from data_tools.inspect_dataset import InspectConfig, inspect

    out = Path(args.out)
    cfg = CollectConfig(
        tasks=["water"],
        root=str(out / "datasets"),
        demos=args.demos,
        success_fraction=1 / 3,
        explore_episodes=2,
        explore_steps=40,
        aux_episodes=1,
        aux_steps=40,
        image_size=args.image_size,
    )
    report = collect_task(cfg, "water")
    summary = inspect(InspectConfig(root=report["root"], out=str(out / "inspect")))
    plan = push(PushConfig(root=report["root"], repo_id="your-name/ucmr_water_demo", dry_run=True))
    (out / "hub_card_preview.md").write_text(plan["card"])
    result = {
        "dataset": report["root"],
        "episodes": report["finalize"]["episodes"],
        "frames": report["finalize"]["frames"],
        "labeler_accuracy": report["finalize"]["labeler_accuracy"],
        "inspect": summary["out"],
        "pngs": len(summary["pngs"]),
        "hub_files": plan["files"],
    }
    print(json.dumps(result))
    return result


def main(argv: list[str] | None = None) -> int:
    return cli.run_cli(DemoDataConfig, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
