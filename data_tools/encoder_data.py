"""ucmr datasets -> the arrays UCMR encoder training consumes (`EncoderTrainingSet`).

Training frames are the demonstrations and the robot exploration frames; the empty-handed waving
episodes (kind "aux") become the auxiliary pools of the Task-Performer Mixup, tagged by performer.
Episode indices are made unique across datasets. Frames are decoded once per video file (not per
item), optionally resized and strided, because a whole training set is held in memory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from data_tools.dataset import iter_episode_frames, read_columns, resolve_root, validate_dataset
from data_tools.media import CAMERA_IMAGES, IMAGE_SOURCE_FIELD
from data_tools.schema import read_episode_records
from ucmr_policy.constants import LABEL_KEY, PERFORMER_KEY
from ucmr_policy.encoders.data import EncoderTrainingSet


def load_encoder_arrays(
    roots: list[str | Path] | None = None,
    repo_ids: list[str] | None = None,
    *,
    image_size: int | None = None,
    frame_stride: int = 1,
) -> dict[str, np.ndarray]:
    """images/audio_label/performer/episode_index (training frames) and aux_images/aux_performer."""
    if frame_stride < 1:
        raise ValueError(f"frame_stride must be >= 1, got {frame_stride}")
    paths = [resolve_root(r) for r in (roots or [])] + [resolve_root(repo_id=r) for r in (repo_ids or [])]
    if not paths:
        raise ValueError("give at least one dataset root or repo id")
    out = {k: [] for k in ("images", "audio_label", "performer", "episode_index", "aux_images", "aux_performer")}
    offset = 0
    for root in paths:
        validate_dataset(root, min_label_classes=1)
        records = read_episode_records(root)
        placeholders = [
            r.episode_index for r in records if r.extra.get(IMAGE_SOURCE_FIELD) not in (None, CAMERA_IMAGES)
        ]
        if placeholders:
            raise ValueError(
                f"{root}: episodes {placeholders} have placeholder images (converted from audio-only recordings: "
                "a still or black frames), which an image encoder cannot learn from: train on camera frames"
            )
        kinds = {r.episode_index: r.kind for r in records}
        cols = read_columns(root, ["episode_index", "frame_index", LABEL_KEY, PERFORMER_KEY])
        n_eps = 0
        for ep, frames in iter_episode_frames(root, image_size):
            sel = cols["episode_index"] == ep
            order = np.argsort(cols["frame_index"][sel])
            keep = np.arange(len(frames))[::frame_stride]
            labels = cols[LABEL_KEY][sel][order][keep]
            performer = cols[PERFORMER_KEY][sel][order][keep]
            if kinds.get(ep) == "aux":
                out["aux_images"].append(frames[keep])
                out["aux_performer"].append(performer)
            else:
                out["images"].append(frames[keep])
                out["audio_label"].append(labels)
                out["performer"].append(performer)
                out["episode_index"].append(np.full(len(keep), offset + ep, np.int64))
            n_eps = max(n_eps, ep + 1)
        offset += n_eps
    size = image_size or (out["images"][0].shape[1] if out["images"] else 0)
    empty_img = np.zeros((0, size, size, 3), np.uint8)
    return {
        k: (np.concatenate(v) if v else (empty_img if "images" in k else np.zeros(0, np.int64))) for k, v in out.items()
    }


def load_encoder_training_set(
    roots: list[str | Path] | None = None,
    repo_ids: list[str] | None = None,
    *,
    image_size: int | None = None,
    frame_stride: int = 1,
) -> EncoderTrainingSet:
    """The encoder's `EncoderTrainingSet` (validated), ready for `ucmr_policy.encoders.train.train`."""
    a = load_encoder_arrays(roots, repo_ids, image_size=image_size, frame_stride=frame_stride)
    return EncoderTrainingSet(
        images=a["images"],
        audio_label=a["audio_label"],
        performer=a["performer"],
        episode_index=a["episode_index"],
        aux_images=a["aux_images"],
        aux_performer=a["aux_performer"],
    ).validate()
