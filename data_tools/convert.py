"""`ucmr-convert`: real recordings -> a ucmr LeRobot dataset (performer human, no actions).

    ucmr-convert --inputs '[pour1.mp4,pour2.mov]' --root outputs/datasets/real
    ucmr-convert --inputs '[pour1.mp4]' --audio '[pour1.wav]' --root ...
    ucmr-convert ... --labeler_path outputs/datasets/water/meta/ucmr_labeler.json

Each input (a phone video with its AAC track, or a video plus a separate WAV) becomes one episode:
frames resampled to 20 Hz (the frame on screen at k/20 s), each with the 50 ms audio window that
ends at its timestamp (the first frame's window is silence, as after a simulator reset), resampled
to the schema's sample rate, square centre crop. Labels come from the unsupervised labeler, fitted
on the converted windows or loaded with --labeler_path. Every input is checked before anything is
written, and the dataset is built in a temp directory renamed into place at the end: a bad file
(no audio track, unreadable, empty, audio and video of different lengths) gives one error and
leaves no partial dataset behind.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from data_tools.media import MediaError, read_audio, read_video
from data_tools.schema import (
    NO_GROUND_TRUTH,
    DataToolsError,
    EpisodeArrays,
    EpisodeRecord,
    SchemaError,
    building_directory,
    make_features,
)
from ucmr_policy.audio.labeler import LabelerConfig
from ucmr_policy.constants import (
    CONTINUOUS_ACTION_DIM,
    DEFAULT_IMAGE_SIZE,
    DEFAULT_SAMPLE_RATE,
    FPS,
    HUMAN,
    PERFORMER_NAMES,
    STATE_DIM,
    window_samples,
)


class ConvertError(DataToolsError):
    """Conversion refused; nothing was written."""


@dataclass
class ConvertConfig:
    """What `ucmr-convert` reads and writes; the input lists must line up one entry per recording."""

    inputs: list[str] = field(default_factory=list)  # videos (mp4/mov/...), one episode each
    audio: list[str] | None = None  # optional separate audio (WAV), one per input, same order
    root: str = "outputs/datasets/real"
    repo_id: str = "local/ucmr_real"
    task: str = "pour water into the cup"  # LeRobot task string of every frame
    material: str | None = "water"
    cup: str | None = None
    success: list[bool] | None = None  # optional outcome per input (unknown otherwise)
    image_size: int = DEFAULT_IMAGE_SIZE
    sample_rate: int = DEFAULT_SAMPLE_RATE
    video: bool = True
    vcodec: str | None = None
    max_av_mismatch_s: float = 0.25  # audio and video may differ by this much (phones: tens of ms)
    labeler_path: str | None = None
    labeler: LabelerConfig = field(default_factory=LabelerConfig)
    overwrite: bool = False

    def __post_init__(self) -> None:
        problems = []
        if not self.inputs:
            problems.append("convert needs --inputs (a list of video files)")
        if self.audio is not None and len(self.audio) != len(self.inputs):
            problems.append(f"--audio must list one file per input ({len(self.inputs)}), got {len(self.audio)}")
        if self.success is not None and len(self.success) != len(self.inputs):
            problems.append(f"--success must list one value per input ({len(self.inputs)}), got {len(self.success)}")
        if problems:
            raise SchemaError("invalid convert config:\n  - " + "\n  - ".join(problems))


def recording_to_episode(
    video_path: str | Path,
    audio_path: str | Path | None,
    *,
    image_size: int,
    sample_rate: int,
    task: str,
    max_mismatch_s: float = 0.25,
) -> tuple[EpisodeArrays, dict]:
    """One recording as schema arrays; raises MediaError naming the problem."""
    from ucmr_policy.audio.formants import formant_features_batch

    video_path = Path(video_path)
    audio_src = Path(audio_path) if audio_path else video_path
    timing = read_video(video_path, None, image_size)
    track = read_audio(audio_src, sample_rate)
    gap = abs(timing.duration_s - track.duration_s)
    if gap > max_mismatch_s:
        raise MediaError(
            f"{video_path}: mismatched durations: the video lasts {timing.duration_s:.2f} s but "
            f"the audio ({audio_src.name}) {track.duration_s:.2f} s; they differ by {gap:.2f} s "
            f"> {max_mismatch_s} s, so frames and sound would not line up"
        )
    duration = min(timing.duration_s, track.duration_s)
    n_frames = int(np.floor(duration * FPS + 1e-6))
    if n_frames < 2:
        raise MediaError(f"{video_path}: only {duration:.3f} s of overlapping audio and video (need >= {2 / FPS} s)")
    times = np.arange(n_frames) / FPS
    frames = read_video(video_path, times, image_size).frames
    n = window_samples(sample_rate)
    padded = np.concatenate([np.zeros(n, np.float32), track.samples])
    ends = np.round(times * sample_rate).astype(int) + n  # window k ends at frame k (index in `padded`)
    if ends[-1] > len(padded):
        padded = np.concatenate([padded, np.zeros(ends[-1] - len(padded), np.float32)])
    windows = np.stack([padded[e - n : e] for e in ends]).astype(np.float32)
    arrays = EpisodeArrays(
        image=frames,
        audio=windows,
        formants=formant_features_batch(windows, sample_rate),
        state=np.zeros((n_frames, STATE_DIM), np.float32),
        action=np.zeros((n_frames, CONTINUOUS_ACTION_DIM), np.float32),
        action_mask=np.zeros(n_frames, np.float32),
        performer=np.full(n_frames, HUMAN, np.int64),
        gt_label=np.full(n_frames, NO_GROUND_TRUTH, np.int64),
        task=task,
    )
    info = {
        "video": str(video_path),
        "audio": str(audio_src),
        "video_duration_s": timing.duration_s,
        "audio_duration_s": track.duration_s,
        "frames": n_frames,
    }
    return arrays, info


def convert(cfg: ConvertConfig) -> dict:
    """Convert every input or nothing; returns the finalize report."""
    from data_tools.finalize import finalize_dataset

    root = Path(cfg.root)
    if root.exists() and not cfg.overwrite:
        raise ConvertError(f"{root} already exists (pass --overwrite true to replace it)")
    audio = cfg.audio or [None] * len(cfg.inputs)
    episodes, problems = [], []
    for i, (video_path, audio_path) in enumerate(zip(cfg.inputs, audio, strict=True)):
        try:
            arrays, info = recording_to_episode(
                video_path,
                audio_path,
                image_size=cfg.image_size,
                sample_rate=cfg.sample_rate,
                task=cfg.task,
                max_mismatch_s=cfg.max_av_mismatch_s,
            )
        except MediaError as err:
            problems.append(str(err))
            continue
        record = EpisodeRecord(
            episode_index=-1,
            kind="demo",
            performer=PERFORMER_NAMES[HUMAN],
            length=len(arrays),
            key=f"real/{i:05d}",
            source=Path(video_path).name,
            material=cfg.material,
            cup=cfg.cup,
            success=None if cfg.success is None else bool(cfg.success[i]),
            extra=info,
        )
        episodes.append((arrays, record))
    if problems:
        raise ConvertError("cannot convert (nothing was written):\n  - " + "\n  - ".join(problems))
    features = make_features(cfg.image_size, cfg.sample_rate, video=cfg.video)
    try:
        with building_directory(root, "converting") as tmp:
            from data_tools.store import write_dataset

            write_dataset(tmp, cfg.repo_id, features, episodes, use_videos=cfg.video, vcodec=cfg.vcodec)
            meta = {
                "source": "recordings",
                "sources": [str(p) for p in cfg.inputs],
                "audio_sources": [str(p) for p in cfg.audio] if cfg.audio else None,
            }
            report = finalize_dataset(
                tmp,
                repo_id=cfg.repo_id,
                labeler_path=cfg.labeler_path,
                labeler_config=cfg.labeler,
                extra_meta=meta,
            )
    except ValueError as err:
        raise ConvertError(f"cannot convert (nothing was written): {err}") from err
    report["root"] = str(root)
    return report


def main(argv: list[str] | None = None) -> int:
    import json

    from data_tools.cli import run_cli

    def body(cfg: ConvertConfig) -> None:
        report = convert(cfg)
        keys = ("root", "episodes", "frames", "label_counts", "kinds_found", "label_counts_by_episode")
        print(json.dumps({k: report[k] for k in keys}))

    return run_cli(ConvertConfig, body, argv)


if __name__ == "__main__":
    raise SystemExit(main())
