"""`make demo` data step: collect a small water dataset and write its inspect PNGs.

    python -m data_tools.demo --out outputs/demo/data

Shows the whole data path in about a minute on a laptop CPU: simulated human demonstrations (a
success, a spill, an overpour), robot exploration and empty-handed waving -> a LeRobot v3 dataset
with audio windows, formants and unsupervised labels -> summary.md and one PNG per episode (frames
over a spectrogram with the labeler's and the simulator's label bands) -> the Hub card a push would
upload (dry run, no network).
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path


def main(argv: list[str] | None = None) -> dict:
    from data_tools import quiet_third_party
    from data_tools.collect import CollectConfig, collect_task
    from data_tools.hub import PushConfig, push
    from data_tools.inspect_dataset import InspectConfig, inspect

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/demo/data"))
    parser.add_argument("--demos", type=int, default=3)
    parser.add_argument("--image-size", type=int, default=64)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    quiet_third_party()
    cfg = CollectConfig(
        tasks=["water"],
        root=str(args.out / "datasets"),
        demos=args.demos,
        success_fraction=1 / 3,
        explore_episodes=2,
        explore_steps=40,
        aux_episodes=1,
        aux_steps=40,
        image_size=args.image_size,
    )
    report = collect_task(cfg, "water")
    summary = inspect(InspectConfig(root=report["root"], out=str(args.out / "inspect")))
    plan = push(PushConfig(root=report["root"], repo_id="your-name/ucmr_water_demo", dry_run=True))
    (args.out / "hub_card_preview.md").write_text(plan["card"])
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


if __name__ == "__main__":
    main()
