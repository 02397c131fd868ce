"""`ucmr-convert` on audio-only recordings: real ESC-50 pours become datasets with placeholder images.

A recording with no video stream (wav, or an m4a whose container simply has no video) is converted
for labelling and inspection; its frames are black or a `--still`, and the episode record, dataset
meta and card say so, so that an image encoder is never trained on them by accident.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from data_tools import quiet_third_party
from data_tools.media import BLANK_IMAGES, IMAGE_SOURCE_FIELD, IMAGE_SOURCES_FIELD, STILL_IMAGES
from data_tools.real_pours import ESC50_FOLDER, real_pours_dir
from data_tools.schema import read_dataset_meta, read_episode_records
from ucmr_policy.constants import AUDIO_KEY, DEFAULT_SAMPLE_RATE, FPS, IMAGE_KEY, window_samples

quiet_third_party()
pytestmark = pytest.mark.filterwarnings("ignore:Cannot enable progress bars")
SIZE = 32


def _esc50_clip() -> Path:
    folder = real_pours_dir()
    clips = sorted((folder / ESC50_FOLDER).glob("*.wav")) if folder else []
    if not clips:
        pytest.skip("no ESC-50 pouring clips (tests/data/real_pours/esc50_pouring/ or $UCMR_REAL_POURS absent)")
    return clips[0]


def _convert(tmp_path: Path, inputs: list[Path], **kw) -> Path:
    from data_tools.convert import ConvertConfig, convert

    report = convert(
        ConvertConfig(inputs=[str(p) for p in inputs], root=str(tmp_path / "ds"), image_size=SIZE, video=False, **kw)
    )
    return Path(report["root"])


def _images_and_audio(root: Path) -> tuple[np.ndarray, np.ndarray]:
    """Every frame's image (HWC uint8) and audio window, as LeRobotDataset returns them."""
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/ucmr_real", root=root)
    items = [ds[i] for i in range(len(ds))]
    images = np.stack([np.round(it[IMAGE_KEY].numpy().transpose(1, 2, 0) * 255) for it in items]).astype(np.uint8)
    return images, np.stack([it[AUDIO_KEY].numpy() for it in items])


def test_an_esc50_clip_converts_with_black_frames_and_its_own_samples(tmp_path):
    import soundfile as sf
    from scipy.signal import resample_poly

    clip = _esc50_clip()
    root = _convert(tmp_path, [clip])
    images, windows = _images_and_audio(root)

    native, rate = sf.info(clip).samplerate, DEFAULT_SAMPLE_RATE
    samples, _ = sf.read(clip, dtype="float32")
    assert len(images) == int(np.floor(len(samples) / native * FPS))  # frames at k/FPS over the clip (5 s -> 100)
    assert images.shape[1:] == (SIZE, SIZE, 3) and not np.any(images)  # black

    g = np.gcd(native, rate)
    expected = np.clip(resample_poly(samples, rate // g, native // g), -1, 1).astype(np.float32)
    n = window_samples(rate)
    assert not np.any(windows[0])  # frame 0's window ends at t = 0: silence, as after a simulator reset
    np.testing.assert_allclose(windows[1:].reshape(-1), expected[: (len(windows) - 1) * n], atol=1e-6)

    (record,) = read_episode_records(root)
    assert record.extra[IMAGE_SOURCE_FIELD] == BLANK_IMAGES and record.extra["video"] is None
    meta = read_dataset_meta(root)
    assert meta[IMAGE_SOURCES_FIELD] == [BLANK_IMAGES] and meta["still"] is None
    assert IMAGE_SOURCE_FIELD in (root / "README.md").read_text()  # the card points at the field

    from data_tools.encoder_data import load_encoder_arrays

    with pytest.raises(ValueError, match="placeholder images"):  # and no encoder trains on the black frames
        load_encoder_arrays([root])


def _write_audio(path: Path, samples: np.ndarray, rate: int, *, cover_art: bool = False) -> None:
    """AAC in an mp4 container with no video stream (a phone's voice recorder), or an mp3 with cover art.

    Cover art is a one-picture video stream marked `attached_pic`: it is not video, so not the recording's frames.
    """
    import av

    mp3 = path.suffix == ".mp3"
    with av.open(str(path), "w", format="mp3" if mp3 else "mp4") as c:
        a = c.add_stream("libmp3lame" if mp3 else "aac", rate=rate)
        a.layout = "mono"
        if cover_art:
            art = c.add_stream("mjpeg", rate=1)
            art.width = art.height = 16
            art.pix_fmt = "yuvj420p"
            art.disposition = av.stream.Disposition.attached_pic.value
            picture = np.full((16, 16, 3), 90, np.uint8)
            for p in [*art.encode(av.VideoFrame.from_ndarray(picture, format="rgb24")), *art.encode()]:
                c.mux(p)
        for i in range(0, len(samples), 1152):
            f = av.AudioFrame.from_ndarray(samples[None, i : i + 1152], format="fltp", layout="mono")
            f.rate = rate
            for p in a.encode(f):
                c.mux(p)
        for p in a.encode():
            c.mux(p)


def test_a_still_image_fills_every_frame_of_an_m4a_and_an_mp3_with_cover_art(tmp_path):
    import soundfile as sf
    from PIL import Image

    clip = _esc50_clip()
    samples, native = sf.read(clip, dtype="float32")
    recordings = [tmp_path / "pour.m4a", tmp_path / "pour.mp3"]
    _write_audio(recordings[0], samples, native)
    _write_audio(recordings[1], samples, native, cover_art=True)
    photo = np.zeros((48, 64, 3), np.uint8)  # landscape: the centre crop drops 8 columns each side
    photo[:, :8] = 255  # cropped away
    photo[:, 8:32, 0] = 200  # red left half of the square, blue right half
    photo[:, 32:56, 2] = 150
    Image.fromarray(photo).save(tmp_path / "cup.png")

    root = _convert(tmp_path, recordings, still=str(tmp_path / "cup.png"))
    images, _ = _images_and_audio(root)
    expected = np.asarray(Image.fromarray(photo[:, 8:56]).resize((SIZE, SIZE), Image.BILINEAR))
    assert np.all(images == expected[None])  # every frame is the cropped, resized still (not the cover art)
    assert not np.any(images[:, :, :, 1])  # the white strip was cropped away

    records = read_episode_records(root)
    assert len(records) == 2
    for record in records:
        assert abs(record.length - len(samples) / native * FPS) <= 1  # lossy codecs pad their last frame
        assert record.extra[IMAGE_SOURCE_FIELD] == STILL_IMAGES and record.extra["still"] == str(tmp_path / "cup.png")
    assert read_dataset_meta(root)[IMAGE_SOURCES_FIELD] == [STILL_IMAGES, STILL_IMAGES]


def test_a_file_with_neither_audio_nor_video_is_refused_with_one_message(tmp_path):
    from data_tools.convert import ConvertConfig, ConvertError, convert

    subtitles = tmp_path / "captions.srt"  # FFmpeg opens it: one subtitle stream, no audio, no video
    subtitles.write_text("1\n00:00:00,000 --> 00:00:01,000\nwater\n\n")
    bad_still = tmp_path / "not_an_image.png"
    bad_still.write_bytes(b"not a picture" * 10)
    cases = [
        (dict(inputs=[str(subtitles)]), subtitles, "neither a video nor an audio track"),
        (dict(inputs=[str(subtitles)], still=str(bad_still)), bad_still, "still"),
    ]
    for kwargs, named, problem in cases:
        out = tmp_path / "bad"
        with pytest.raises(ConvertError, match=problem) as err:
            convert(ConvertConfig(root=str(out), image_size=SIZE, **kwargs))
        problems = [line for line in str(err.value).splitlines() if line.strip()][1:]
        assert len(problems) <= 1 and str(err.value).count(str(named)) == 1, str(err.value)
        assert not out.exists() and not list(tmp_path.glob(".bad*"))
