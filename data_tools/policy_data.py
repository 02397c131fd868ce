"""ucmr datasets -> the successful human demonstrations the multimodal reward compares the robot with.

Which demos count as successful comes from the outcome recorded with each episode (`success` in
`meta/ucmr_episodes.jsonl`: what the simulator judged when a demo was collected, or what the person
said with `ucmr-convert --success` for a real recording), never from volumes at reward time. Each demo
contributes its frames, encoded once by the caller's encoder, the formants stored per frame, and for
the listening audio term the listener's resonance per frame (the `observation.resonance_hz` feature)
and the cup the episode record names (the default cup where it names none we know).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from data_tools.dataset import iter_episode_frames, read_columns, resolve_root, validate_dataset
from data_tools.schema import SchemaError, read_episode_records, sample_rate_of
from ucmr_policy.constants import DEFAULT_CUP, FORMANTS_KEY, RESONANCE_KEY
from ucmr_policy.envs.specs import CUPS
from ucmr_policy.rewards.listening import CupGeometry
from ucmr_policy.rewards.multimodal import DemoBank


def successful_demos(root: str | Path, target_fraction: float | None = None) -> list:
    """Records of the human demonstrations recorded as successful, by episode index (of this target
    fraction, if given: a quantitative dataset holds demos of several, and the robot imitates its own)."""

    def wanted_fraction(record) -> bool:
        if target_fraction is None:
            return True
        return record.target_fraction is not None and abs(record.target_fraction - target_fraction) < 1e-9

    records = read_episode_records(root)
    wanted = [r for r in records if r.kind == "demo" and r.performer == "human" and r.success and wanted_fraction(r)]
    return sorted(wanted, key=lambda r: r.episode_index)


def successful_demo_indices(root: str | Path, target_fraction: float | None = None) -> list[int]:
    """Episode indices of `successful_demos`."""
    return [r.episode_index for r in successful_demos(root, target_fraction)]


def demo_cup(record) -> CupGeometry:
    """The cup a demo was poured into: the one its episode record names, else the default cup."""
    return CupGeometry.of(record.cup if record.cup in CUPS else DEFAULT_CUP)


def load_demo_start_states(
    root: str | Path | None = None, repo_id: str | None = None, target_fraction: float | None = None
) -> list[list]:
    """Per successful human demo, the `PourState` at each of its frames (ACGD's demo resets),
    from a replay of the simulated episode (a real recording has no simulator state: one clear error)."""
    from data_tools.collect import collection_env, replay_pour_states
    from data_tools.schema import read_dataset_meta

    path = resolve_root(root) if root is not None else resolve_root(repo_id=repo_id)
    records = successful_demos(path, target_fraction)
    if not records:
        raise SchemaError(f"{path} has no successful human demonstration to start episodes from")
    meta = read_dataset_meta(path)
    if "collect_config" not in meta:
        raise SchemaError(f"{path} holds no simulated episodes (no collect_config): ACGD's demo resets need them")
    env = collection_env(meta["collect_config"], records[0].task)
    try:
        return [replay_pour_states(path, record, env) for record in records]
    finally:
        env.close()


def load_demo_bank(
    root: str | Path | None = None,
    repo_id: str | None = None,
    *,
    encode: Callable[[np.ndarray], np.ndarray],
    image_size: int | None = None,
    sample_rate: int | None = None,
    target_fraction: float | None = None,
    with_resonance: bool = False,
) -> DemoBank:
    """The `DemoBank` of a dataset's successful human demos; `encode` maps (T, H, W, 3) uint8 -> (T, D).
    `with_resonance`: also each demo's resonance per frame and its cup (the listening audio term)."""
    path = resolve_root(root) if root is not None else resolve_root(repo_id=repo_id)
    info = validate_dataset(path, min_label_classes=1)
    from lerobot.datasets import LeRobotDatasetMetadata

    features = LeRobotDatasetMetadata(f"local/{path.name}", root=path).features
    problems = []
    if FORMANTS_KEY not in features:
        problems.append(f"{path} has no {FORMANTS_KEY!r} feature: the audio reward needs the demos' formants")
    elif sample_rate is not None and sample_rate_of(features) != sample_rate:
        problems.append(
            f"{path} was recorded at {sample_rate_of(features)} Hz but the robot hears {sample_rate} Hz: "
            "formants of different rates are not comparable"
        )
    if with_resonance and RESONANCE_KEY not in features:
        problems.append(f"{path} has no {RESONANCE_KEY!r} feature: the listening term needs the demos' resonance")
    records = {r.episode_index: r for r in successful_demos(path, target_fraction)}
    wanted = sorted(records)
    if not wanted:
        problems.append(
            f"{path} has no human demonstration recorded as successful"
            + (f" at target fraction {target_fraction}" if target_fraction is not None else "")
            + " (meta episodes: "
            f"{info.get('episodes', '?')}); record outcomes with ucmr-convert --success or collect successful demos"
        )
    if problems:
        raise SchemaError("; ".join(problems))
    cols = read_columns(path, ["episode_index", "frame_index", FORMANTS_KEY, *([RESONANCE_KEY] * with_resonance)])
    image_features, formants, resonance, cups = [], [], [], []
    for ep, frames in iter_episode_frames(path, image_size):
        if ep not in wanted:
            continue
        sel = np.flatnonzero(cols["episode_index"] == ep)
        order = sel[np.argsort(cols["frame_index"][sel])]
        image_features.append(np.asarray(encode(frames), np.float32))
        formants.append(np.asarray(cols[FORMANTS_KEY][order], np.float32))
        if with_resonance:
            resonance.append(np.asarray(cols[RESONANCE_KEY][order], np.float32).reshape(-1))
            cups.append(demo_cup(records[ep]))
    if not with_resonance:
        return DemoBank(image_features=image_features, formants=formants)
    return DemoBank(image_features=image_features, formants=formants, resonance_hz=resonance, cups=cups)
