"""Reading real recordings with PyAV (torchcodec cannot load FFmpeg here): frames and audio.

Phones record H.264 (or HEVC) video with AAC audio in mp4/mov; a separate microphone gives WAV.
Both go through the same FFmpeg demuxer/decoder, so a file is read one way whatever its container.
Timing comes from the decoder's timestamps (which honour mp4 edit lists), not from frame counts.
An audio-only recording (wav, flac, or m4a/mp3/ogg without a video stream; cover art is not video)
has no frames: the converter gives its dataset a still image or blank frames, and says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from data_tools.schema import DataToolsError


class MediaError(DataToolsError):
    """A recording that cannot be converted; the message names the file and the problem."""


# What a converted episode's images are. Only CAMERA_IMAGES show the scene; the other two are placeholders
# for audio-only recordings, recorded per episode (record.extra) and per input (dataset meta) so that
# nobody trains an image encoder on them by accident.
IMAGE_SOURCE_FIELD = "image_source"  # key in an episode record's `extra`
IMAGE_SOURCES_FIELD = "image_sources"  # key in the dataset meta: one entry per input, in `sources` order
CAMERA_IMAGES, STILL_IMAGES, BLANK_IMAGES = "camera", "still", "blank"


@dataclass(frozen=True)
class Streams:
    """Which kinds of track a media file holds (attached cover art does not count as video)."""

    video: bool
    audio: bool


@dataclass
class AudioTrack:
    samples: np.ndarray  # (n,) float32 mono in [-1, 1], at `sample_rate`, sample 0 at t = 0
    sample_rate: int

    @property
    def duration_s(self) -> float:
        return len(self.samples) / self.sample_rate


@dataclass
class VideoTrack:
    frames: np.ndarray  # (m, S, S, 3) uint8, centre-cropped to a square and resized
    times_s: np.ndarray  # (m,) presentation time of each frame
    duration_s: float


def _open(path: Path, what: str = "media"):
    import av

    if not path.exists():
        raise MediaError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise MediaError(f"{path}: empty {what} file (0 bytes)")
    try:
        return av.open(str(path))
    except (av.error.FFmpegError, OSError, ValueError) as err:
        raise MediaError(f"{path}: unreadable media file ({err})") from err


def _camera_streams(container) -> list:
    """Video streams that are moving pictures: an mp3/m4a's cover art is an `attached_pic` video stream."""
    import av

    return [s for s in container.streams.video if not s.disposition & av.stream.Disposition.attached_pic]


def probe_streams(path: str | Path, what: str = "media") -> Streams:
    """Open `path` (one clear MediaError if it cannot be) and say whether it has video and audio."""
    path = Path(path)
    with _open(path, what) as c:
        return Streams(video=bool(_camera_streams(c)), audio=bool(c.streams.audio))


def read_still(path: str | Path, image_size: int) -> np.ndarray:
    """An image file as one (S, S, 3) uint8 frame: EXIF rotation applied, centre-cropped and resized like video."""
    from PIL import Image, ImageOps, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise MediaError(f"{path}: no such still image")
    try:
        with Image.open(path) as img:
            rgb = np.asarray(ImageOps.exif_transpose(img).convert("RGB"))
    except UnidentifiedImageError as err:  # its message repeats the path
        raise MediaError(f"{path}: unreadable still image (not an image format Pillow can decode)") from err
    except OSError as err:
        raise MediaError(f"{path}: unreadable still image ({err})") from err
    return _square(rgb, image_size)


def _to_mono_float(frame) -> np.ndarray:
    arr = frame.to_ndarray()
    channels = len(frame.layout.channels)
    if not frame.format.is_planar:
        arr = arr.reshape(-1, channels).T
    if np.issubdtype(arr.dtype, np.integer):
        arr = arr.astype(np.float32) / float(np.iinfo(arr.dtype).max + 1)
    return arr.astype(np.float32).mean(axis=0)


def read_audio(path: str | Path, sample_rate: int) -> AudioTrack:
    """First audio track, mixed to mono and resampled to `sample_rate` (polyphase, exact ratio)."""
    import av
    from scipy.signal import resample_poly

    path = Path(path)
    with _open(path, "audio") as c:
        if not c.streams.audio:
            raise MediaError(f"{path}: no audio track (record with sound, or pass the microphone's WAV with --audio)")
        stream = c.streams.audio[0]
        native = stream.codec_context.sample_rate or stream.rate
        chunks, starts = [], []
        try:
            for frame in c.decode(stream):
                chunks.append(_to_mono_float(frame))
                starts.append(frame.time if frame.time is not None else None)
        except av.error.FFmpegError as err:
            raise MediaError(f"{path}: audio track cannot be decoded ({err})") from err
    if not chunks or sum(len(x) for x in chunks) == 0:
        raise MediaError(f"{path}: the audio track is empty")
    # Place the chunks on the timeline (gaps become silence, pre-roll before t = 0 is dropped).
    t0 = starts[0] if starts[0] is not None else 0.0
    total = int(round(max(t0, 0) * native)) + sum(len(x) for x in chunks)
    timeline = np.zeros(total + native, np.float32)
    cursor = 0
    end = 0
    for x, t in zip(chunks, starts, strict=True):
        pos = int(round(t * native)) if t is not None else cursor
        if pos < 0:
            x, pos = x[-pos:], 0
        if pos + len(x) > len(timeline):
            timeline = np.concatenate([timeline, np.zeros(pos + len(x) - len(timeline), np.float32)])
        timeline[pos : pos + len(x)] = x
        cursor = pos + len(x)
        end = max(end, cursor)
    timeline = timeline[:end]
    if native != sample_rate:
        from math import gcd

        g = gcd(int(native), int(sample_rate))
        timeline = resample_poly(timeline, sample_rate // g, native // g).astype(np.float32)
    return AudioTrack(np.clip(timeline, -1.0, 1.0), int(sample_rate))


def _square(img: np.ndarray, size: int) -> np.ndarray:
    from PIL import Image

    h, w = img.shape[:2]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    crop = img[top : top + side, left : left + side]
    if side == size:
        return np.ascontiguousarray(crop)
    return np.asarray(Image.fromarray(crop).resize((size, size), Image.BILINEAR))


def read_video(path: str | Path, times_s: np.ndarray | None, image_size: int) -> VideoTrack:
    """Frames shown at each of `times_s` (the last frame presented at or before t), cropped and resized.

    With `times_s=None` only the timing is read (for validation before any decoding work).
    """
    import av

    path = Path(path)
    with _open(path, "video") as c:
        streams = _camera_streams(c)
        if not streams:
            raise MediaError(f"{path}: no video track")
        stream = streams[0]
        stream.thread_type = "AUTO"
        rate = float(stream.average_rate or stream.guessed_rate or 30)
        frames, times = [], []
        want = None if times_s is None else np.asarray(times_s, dtype=float)
        next_i = 0
        shown = None  # the decoded frame on screen, converted to RGB only if some wanted time uses it
        shown_img = None

        def current() -> np.ndarray:
            nonlocal shown_img
            if shown_img is None:
                img = shown.to_ndarray(format="rgb24")
                k = int(round((shown.rotation or 0) / 90)) % 4  # display matrix: counterclockwise degrees
                shown_img = _square(np.rot90(img, k) if k else img, image_size)
            return shown_img

        try:
            for frame in c.decode(stream):
                t = frame.time if frame.time is not None else len(times) / rate
                times.append(t)
                if want is None:
                    continue
                if shown is not None:  # wanted times before this frame still see the previous one
                    while next_i < len(want) and want[next_i] < t - 1e-6:
                        frames.append(current())
                        next_i += 1
                first = shown is None
                shown, shown_img = frame, None
                if first:  # wanted times before the first frame see the first frame
                    while next_i < len(want) and want[next_i] < t - 1e-6:
                        frames.append(current())
                        next_i += 1
        except av.error.FFmpegError as err:
            raise MediaError(f"{path}: video track cannot be decoded ({err})") from err
        if not times:
            raise MediaError(f"{path}: empty video (no frames)")
        if want is not None:
            while next_i < len(want):
                frames.append(current())
                next_i += 1
    duration = float(times[-1] - min(times[0], 0.0)) + 1.0 / rate
    arr = np.stack(frames) if frames else np.zeros((0, image_size, image_size, 3), np.uint8)
    return VideoTrack(arr, np.asarray(times), duration)
