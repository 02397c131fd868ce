"""`ucmr-merge`: merge ucmr datasets (e.g. human demonstrations + robot exploration) into one.

    ucmr-merge --roots '[outputs/human,outputs/robot]' --out outputs/both

LeRobot's `aggregate_datasets` copies the frames and videos (it requires equal fps, robot type and
features, which the shared schema guarantees when image size and sample rate agree; otherwise this
says which one differs). The per-episode sidecar is concatenated with re-based episode indices.
Labels of the merged set come from one labeler: refitted on all merged windows, or the one given
by --labeler_path, so that noise / pour-in / pour-out mean the same in every frame. Built in a temp
directory and renamed into place: an interrupted merge leaves nothing half-made.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from data_tools.dataset import validate_dataset
from data_tools.schema import (
    SchemaError,
    building_directory,
    check_features,
    read_episode_records,
    sample_rate_of,
    write_dataset_meta,
    write_episode_records,
)
from ucmr_policy.audio.labeler import LabelerConfig
from ucmr_policy.constants import IMAGE_KEY, ROBOT_TYPE


@dataclass
class MergeConfig:
    roots: list[str] = field(default_factory=list)
    out: str = "outputs/datasets/merged"
    repo_id: str = "local/ucmr_merged"
    labeler_path: str | None = None  # apply this labeler; default: refit on the merged windows
    labeler: LabelerConfig = field(default_factory=LabelerConfig)
    overwrite: bool = False


def _check_mergeable(roots: list[Path]) -> None:
    from lerobot.datasets import LeRobotDatasetMetadata

    metas = [LeRobotDatasetMetadata(f"local/{r.name}", root=r) for r in roots]
    ref = metas[0]
    problems = []
    for root, m in zip(roots, metas, strict=True):
        check_features(m.features)
        if sample_rate_of(m.features) != sample_rate_of(ref.features):
            problems.append(
                f"wrong sample rate: {root} has {sample_rate_of(m.features)} Hz audio, "
                f"{roots[0]} {sample_rate_of(ref.features)} Hz"
            )
        a, b = m.features[IMAGE_KEY], ref.features[IMAGE_KEY]
        if a["dtype"] != b["dtype"] or tuple(a["shape"]) != tuple(b["shape"]):
            problems.append(
                f"images differ: {root} has {a['dtype']} {tuple(a['shape'])}, {roots[0]} has "
                f"{b['dtype']} {tuple(b['shape'])}"
            )
        if m.fps != ref.fps or m.robot_type != ROBOT_TYPE:
            problems.append(f"{root}: fps {m.fps} / robot_type {m.robot_type!r} (expected {ref.fps} / {ROBOT_TYPE!r})")
    if problems:
        raise SchemaError("cannot merge:\n  - " + "\n  - ".join(problems))


def merge(cfg: MergeConfig) -> dict:
    from lerobot.datasets.aggregate import aggregate_datasets

    from data_tools.finalize import finalize_dataset

    roots = [Path(r) for r in cfg.roots]
    if len(roots) < 2:
        raise SchemaError("merge needs at least two --roots")
    out = Path(cfg.out)
    if out.exists() and not cfg.overwrite:
        raise SchemaError(f"{out} already exists (pass --overwrite true to replace it)")
    for r in roots:
        validate_dataset(r, min_label_classes=1)  # a robot-only part may be all noise; the merge is refitted
    _check_mergeable(roots)
    with building_directory(out, "merging") as tmp:
        aggregate_datasets([f"local/{r.name}" for r in roots], cfg.repo_id, roots=roots, aggr_root=tmp)
        records, offset, sources = [], 0, []
        for r in roots:
            part = sorted(read_episode_records(r), key=lambda x: x.episode_index)
            for rec in part:
                rec = dataclasses.replace(
                    rec,
                    episode_index=rec.episode_index + offset,
                    key=f"{r.name}/{rec.key}",
                    extra={**rec.extra, "merged_from": str(r)},
                )
                records.append(rec)
            offset += len(part)
            sources.append(str(r))
        write_episode_records(tmp, records)
        write_dataset_meta(tmp, {"source": "merge", "sources": sources})
        report = finalize_dataset(
            tmp,
            repo_id=cfg.repo_id,
            labeler_path=cfg.labeler_path,
            labeler_config=cfg.labeler,
            extra_meta={"source": "merge", "sources": sources},
        )
    report["root"] = str(out)
    return report


def main(argv: list[str] | None = None) -> int:
    import json

    from data_tools.cli import run_cli

    def body(cfg: MergeConfig) -> None:
        report = merge(cfg)
        keys = ("root", "episodes", "frames", "labeler_accuracy", "label_counts")
        print(json.dumps({k: report[k] for k in keys}))

    return run_cli(MergeConfig, body, argv)


if __name__ == "__main__":
    raise SystemExit(main())
