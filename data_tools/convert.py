"""`ucmr-convert`: real recordings -> a ucmr LeRobot dataset (performer human, no actions).

    ucmr-convert --inputs '[pour1.mp4,pour2.mov]' --root outputs/datasets/real
    ucmr-convert --inputs '[pour1.mp4]' --audio '[pour1.wav]' --root ...
    ucmr-convert ... --labeler_path outputs/datasets/water/meta/ucmr_labeler.json
    ucmr-convert --inputs '[pour.wav,pour.m4a]' --still photo_of_the_cup.jpg --root ...

Each input (a phone video with its AAC track, or a video plus a separate WAV) becomes one episode:
frames resampled to 20 Hz (the frame on screen at k/20 s), each with the 50 ms audio window that
ends at its timestamp (the first frame's window is silence, as after a simulator reset), resampled
to the schema's sample rate, square centre crop. An audio-only input (wav, flac, m4a/mp3/ogg with no
video stream) is converted the same way for labelling and inspection, its frames at k/20 s over the
audio's duration; a dataset needs an image per frame, so each is `--still` (cropped and resized like
video) or black, and the episode record, dataset meta and card say which, so that nobody trains an
image encoder on them. Labels come from the unsupervised labeler, fitted on the converted windows or
loaded with --labeler_path. Every input is checked before anything is written, and the dataset is
built in a temp directory renamed into place at the end: a bad file (no audio track, neither audio
nor video, unreadable, empty, audio and video of different lengths) gives one error and leaves no
partial dataset behind.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from data_tools.media import (
    BLANK_IMAGES,
    CAMERA_IMAGES,
    IMAGE_SOURCE_FIELD,
    IMAGE_SOURCES_FIELD,
    STILL_IMAGES,
    AudioTrack,
    MediaError,
    probe_streams,
    read_audio,
    read_still,
    read_video,
)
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

    inputs: list[str] = field(default_factory=list)  # videos (mp4/mov/...) or audio-only files, one episode each
    audio: list[str] | None = None  # optional separate audio (WAV), one per input, same order
    still: str | None = None  # image for every frame of an audio-only input (default: black frames)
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
            problems.append("convert needs --inputs (a list of video or audio files)")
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
    still: np.ndarray | None = None,
) -> tuple[EpisodeArrays, dict]:
    """One recording as schema arrays; raises MediaError naming the problem.

    `video_path` may be audio-only (no `audio_path` then): its frames are `still` ((S, S, 3) uint8) or black.
    """
    from ucmr_policy.audio.formants import formant_features_batch
    from ucmr_policy.audio.listener import resonance_hz_feature

    video_path = Path(video_path)
    streams = probe_streams(video_path, "video" if audio_path else "media")
    if streams.video:
        frames, track, info = _video_recording(video_path, audio_path, image_size, sample_rate, max_mismatch_s)
    elif audio_path:
        raise MediaError(
            f"{video_path}: no video track to pair with --audio {audio_path} "
            "(an audio-only recording goes in --inputs alone)"
        )
    elif not streams.audio:
        raise MediaError(f"{video_path}: neither a video nor an audio track, so there is nothing to convert")
    else:
        frames, track, info = _audio_only_recording(video_path, image_size, sample_rate, still)
    n_frames = len(frames)
    times = np.arange(n_frames) / FPS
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
        resonance_hz=resonance_hz_feature(windows, sample_rate),
        state=np.zeros((n_frames, STATE_DIM), np.float32),
        action=np.zeros((n_frames, CONTINUOUS_ACTION_DIM), np.float32),
        action_mask=np.zeros(n_frames, np.float32),
        performer=np.full(n_frames, HUMAN, np.int64),
        gt_label=np.full(n_frames, NO_GROUND_TRUTH, np.int64),
        task=task,
    )
    return arrays, {**info, "frames": n_frames}


def _frame_count(path: Path, duration_s: float, what: str) -> int:
    """Frames at k/FPS within `duration_s` (windowing as the simulator's: frame k's window ends at k/FPS)."""
    n_frames = int(np.floor(duration_s * FPS + 1e-6))
    if n_frames < 2:
        raise MediaError(f"{path}: only {duration_s:.3f} s of {what} (need >= {2 / FPS} s)")
    return n_frames


def _video_recording(
    video_path: Path, audio_path: str | Path | None, image_size: int, sample_rate: int, max_mismatch_s: float
) -> tuple[np.ndarray, AudioTrack, dict]:
    """Frames at k/FPS from the video, its (or `audio_path`'s) sound, after checking the two line up."""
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
    n_frames = _frame_count(video_path, min(timing.duration_s, track.duration_s), "overlapping audio and video")
    frames = read_video(video_path, np.arange(n_frames) / FPS, image_size).frames
    info = {
        "video": str(video_path),
        "audio": str(audio_src),
        "video_duration_s": timing.duration_s,
        "audio_duration_s": track.duration_s,
        IMAGE_SOURCE_FIELD: CAMERA_IMAGES,
    }
    return frames, track, info


def _audio_only_recording(
    path: Path, image_size: int, sample_rate: int, still: np.ndarray | None
) -> tuple[np.ndarray, AudioTrack, dict]:
    """An audio-only recording: frames at k/FPS over its duration, every one `still` or black."""
    track = read_audio(path, sample_rate)
    n_frames = _frame_count(path, track.duration_s, "audio")
    image = np.zeros((image_size, image_size, 3), np.uint8) if still is None else still
    info = {
        "video": None,
        "audio": str(path),
        "video_duration_s": None,
        "audio_duration_s": track.duration_s,
        IMAGE_SOURCE_FIELD: BLANK_IMAGES if still is None else STILL_IMAGES,
    }
    return np.broadcast_to(image, (n_frames, *image.shape)), track, info


def convert(cfg: ConvertConfig) -> dict:
    """Convert every input or nothing; returns the finalize report."""
    from data_tools.finalize import finalize_dataset

    root = Path(cfg.root)
    if root.exists() and not cfg.overwrite:
        raise ConvertError(f"{root} already exists (pass --overwrite true to replace it)")
    audio = cfg.audio or [None] * len(cfg.inputs)
    still = None
    if cfg.still:
        try:
            still = read_still(cfg.still, cfg.image_size)
        except MediaError as err:
            raise ConvertError(f"cannot convert (nothing was written): --still {err}") from err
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
                still=still,
            )
            if info[IMAGE_SOURCE_FIELD] == STILL_IMAGES:
                info["still"] = str(cfg.still)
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
    image_sources = [record.extra[IMAGE_SOURCE_FIELD] for _, record in episodes]
    features = make_features(cfg.image_size, cfg.sample_rate, video=cfg.video)
    try:
        with building_directory(root, "converting") as tmp:
            from data_tools.store import write_dataset

            write_dataset(tmp, cfg.repo_id, features, episodes, use_videos=cfg.video, vcodec=cfg.vcodec)
            meta = {
                "source": "recordings",
                "sources": [str(p) for p in cfg.inputs],
                "audio_sources": [str(p) for p in cfg.audio] if cfg.audio else None,
                IMAGE_SOURCES_FIELD: image_sources,
                "still": str(cfg.still) if STILL_IMAGES in image_sources else None,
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
