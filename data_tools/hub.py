"""`ucmr-push`: share a ucmr dataset on the Hugging Face Hub, with a dataset card.

    ucmr-push --root outputs/datasets/water --repo_id me/ucmr_water --dry_run true
    ucmr-push --root outputs/datasets/water --repo_id me/ucmr_water --private true

The dataset is validated first (a dataset with missing features, unlabeled frames or a single-class
label set is refused). `--dry_run` lists every file that would be uploaded, the repo settings and the
card, and touches nothing. The upload itself is LeRobot's `push_to_hub` (which also tags the repo
`v3.0`), so anyone can load it with `LeRobotDataset("me/ucmr_water")`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from data_tools.card import DEFAULT_LICENSE, PAPER, card_description, make_card
from data_tools.dataset import validate_dataset
from data_tools.schema import SchemaError

IGNORED_DIRS = ("images",)  # LeRobot's staging PNGs; push_to_hub skips them too


@dataclass
class PushConfig:
    root: str = ""
    repo_id: str = ""
    private: bool = False
    dry_run: bool = False
    license: str = DEFAULT_LICENSE
    tags: list[str] = field(default_factory=list)
    branch: str | None = None
    push_videos: bool = True
    upload_large_folder: bool = False


def upload_plan(root: str | Path, push_videos: bool = True) -> list[tuple[str, int]]:
    """(relative path, bytes) of every file push_to_hub would upload."""
    root = Path(root)
    skip = set(IGNORED_DIRS) | (set() if push_videos else {"videos"})
    files = []
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if p.is_file() and rel.parts[0] not in skip and not p.name.endswith(".tmp"):
            files.append((rel.as_posix(), p.stat().st_size))
    return files


def push(cfg: PushConfig) -> dict:
    if not cfg.root or not cfg.repo_id:
        raise SchemaError("push needs --root and --repo_id (e.g. --repo_id your-name/ucmr_water)")
    if cfg.repo_id.count("/") != 1:
        raise SchemaError(f"repo_id must look like 'user/name', got {cfg.repo_id!r}")
    summary = validate_dataset(cfg.root)
    files = upload_plan(cfg.root, cfg.push_videos)
    card = make_card(cfg.root, cfg.repo_id, cfg.license, cfg.tags)
    plan = {
        "repo_id": cfg.repo_id,
        "repo_type": "dataset",
        "private": cfg.private,
        "branch": cfg.branch,
        "license": cfg.license,
        "files": len(files),
        "bytes": sum(s for _, s in files),
        "dataset": summary,
        "dry_run": cfg.dry_run,
    }
    if cfg.dry_run:
        plan["file_list"] = [{"path": p, "bytes": s} for p, s in files]
        plan["card"] = str(card)
        return plan
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset(cfg.repo_id, root=cfg.root)
    ds.push_to_hub(
        branch=cfg.branch,
        tags=["ucmr", "audio", "multimodal", "pouring", *cfg.tags],
        license=cfg.license,
        private=cfg.private,
        push_videos=cfg.push_videos,
        upload_large_folder=cfg.upload_large_folder,
        dataset_description=card_description(cfg.root, cfg.license),
        paper=PAPER,
    )
    plan["url"] = f"https://huggingface.co/datasets/{cfg.repo_id}"
    return plan


def main(argv: list[str] | None = None) -> int:
    from data_tools.cli import run_cli

    def body(cfg: PushConfig) -> None:
        plan = push(cfg)
        if not cfg.dry_run:
            print(json.dumps(plan))
            return
        where = f" branch {cfg.branch}" if cfg.branch else ""
        print(f"dry run: would upload {plan['files']} files ({plan['bytes'] / 1e6:.1f} MB) to "
              f"{'private' if cfg.private else 'public'} dataset repo {cfg.repo_id}{where}, "
              f"license {cfg.license}")  # fmt: skip
        for item in plan["file_list"]:
            print(f"  {item['bytes']:>12,d}  {item['path']}")
        print("--- dataset card (README.md) ---")
        print(plan["card"])
        print(json.dumps({k: v for k, v in plan.items() if k not in ("file_list", "card")}))

    return run_cli(PushConfig, body, argv)


if __name__ == "__main__":
    raise SystemExit(main())
