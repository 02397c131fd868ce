"""`ucmr-inspect --html true`: a static page per episode to see and hear what the labeler did.

LeRobot's viewers play no audio. Each episode page (no server: open the file) holds the frames as a
video, the sound in an audio player, the spectrogram with the listener's resonance drawn over it
(`observation.resonance_hz`, an SVG layer: a point per frame where one was heard) and the labeler's
class bands (and the simulator's, where it has them) under a cursor that follows playback, and the
episode's metadata;
`index.html` lists the episodes. The audio element is the clock: the video and the cursor follow
it, so what you see, what you hear and the label under the cursor are the same instant.

The page reports its playback state on `<body>` (`data-played`: seconds played), which is how the
headless-browser test checks that it plays. `?autoplay` in the URL starts playback on load.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from ucmr_policy.constants import FPS, LABEL_NAMES, WINDOW_S

LABEL_COLORS = ("#9e9e9e", "#1e88e5", "#e53935")  # noise grey, pour-in blue, pour-out red (as the PNGs)
RESONANCE_COLOR = "#00e5ff"  # as the PNGs
SPECTROGRAM_PX = (1000, 220)
SPECTROGRAM_NPERSEG = 1024
SPECTROGRAM_TOP_HZ = 16000.0


def write_episode_page(out: Path, episode: dict, frames: np.ndarray, audio: np.ndarray, sample_rate: int,
                       bands: list[tuple[str, np.ndarray]], metadata: dict, *,
                       resonance_hz: np.ndarray) -> Path:  # fmt: skip
    """Writes episode_<i>.html with its .webm (frames), .wav (sound) and spectrogram .png beside it;
    `resonance_hz` ((T,) per frame, 0: none heard) is drawn over the spectrogram."""
    stem = f"episode_{episode['episode_index']:05d}"
    out.mkdir(parents=True, exist_ok=True)
    _write_video(out / f"{stem}.webm", frames)
    _write_wav(out / f"{stem}.wav", audio, sample_rate)
    _write_spectrogram(out / f"{stem}_spectrogram.png", audio, sample_rate)
    duration = len(bands[0][1]) * WINDOW_S
    rows = "".join(_band_html(name, labels) for name, labels in bands)
    overlay = _resonance_svg(resonance_hz, sample_rate)
    legend = " ".join(
        f'<span class="key" style="background:{c}"></span>{html.escape(n)}'
        for c, n in zip(LABEL_COLORS, LABEL_NAMES, strict=True)
    ) + (
        f' <span class="key" style="background:{RESONANCE_COLOR}"></span>resonance heard by the listener (its '
        f"frequency on the spectrogram's axis, 0 to {min(SPECTROGRAM_TOP_HZ, sample_rate / 2) / 1000:g} kHz)"
        if overlay
        else " (the listener heard no resonance in this episode)"
    )
    meta_rows = "".join(
        f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(json.dumps(v) if not isinstance(v, str) else v)}</td></tr>"
        for k, v in metadata.items()
    )
    page = _PAGE.format(
        title=html.escape(f"{stem}: {episode.get('kind')} / {episode.get('performer')}"),
        stem=stem,
        duration=f"{duration:.6f}",
        overlay=overlay,
        bands=rows,
        legend=legend,
        meta=meta_rows,
    )
    path = out / f"{stem}.html"
    path.write_text(page)
    return path


def write_index(out: Path, summary: dict, pages: list[Path]) -> Path:
    linked = {p.stem: p.name for p in pages}
    rows = []
    for e in summary["episodes"]:
        stem = f"episode_{e['episode_index']:05d}"
        name = f'<a href="{linked[stem]}">{stem}</a>' if stem in linked else stem
        shares = " / ".join(f"{100 * e['label_share'][n]:.0f} %" for n in LABEL_NAMES)
        rows.append(f"<tr><td>{name}</td><td>{e['kind']}</td><td>{e['performer']}</td><td>{e['frames']}</td>"
                    f"<td>{shares}</td></tr>")  # fmt: skip
    body = (
        f"<h1>{html.escape(summary['root'])}</h1><p>{len(summary['episodes'])} episodes, {summary['frames']} frames"
        f"</p><table><tr><th>episode</th><th>kind</th><th>performer</th><th>frames</th>"
        f"<th>{' / '.join(LABEL_NAMES)}</th></tr>{''.join(rows)}</table>"
    )
    path = out / "index.html"
    path.write_text(f"<!doctype html><html><head><meta charset='utf-8'><title>dataset</title>{_STYLE}</head>"
                    f"<body>{body}</body></html>")  # fmt: skip
    return path


def _resonance_svg(resonance_hz: np.ndarray, sample_rate: int) -> str:
    """An SVG layer the size of the spectrogram image: frame k's resonance at the middle of its window
    (x) and at its frequency on the image's axis (y); consecutive heard frames joined, zeros (none
    heard) left out. '' when nothing was heard."""
    hz = np.asarray(resonance_hz, np.float64).reshape(-1)
    heard = hz > 0
    if not heard.any():
        return ""
    width, height = SPECTROGRAM_PX
    bin_hz, rows = _spectrogram_rows(sample_rate)
    x = (np.arange(len(hz)) + 0.5) / len(hz) * width
    y = height * (1 - (hz / bin_hz + 0.5) / rows)  # imshow(origin="lower"): row i's centre at (i + 0.5) / rows
    parts = []
    for t in np.flatnonzero(heard):
        parts.append(f"{'L' if t and heard[t - 1] else 'M'}{x[t]:.1f},{y[t]:.1f}")
    data = json.dumps([round(float(v), 1) for v in hz])
    return (
        f'<svg id="resonance" class="overlay" viewBox="0 0 {width} {height}" preserveAspectRatio="none" '
        f'data-resonance-hz=\'{data}\'><path d="{" ".join(parts)}" fill="none" stroke="{RESONANCE_COLOR}" '
        'stroke-width="2.5" stroke-linecap="round" stroke-linejoin="round"/></svg>'
    )


def _spectrogram_rows(sample_rate: int) -> tuple[float, int]:
    """(Hz per row, rows) of the spectrogram image: scipy's bins k * sr / nperseg up to the top shown."""
    bin_hz = sample_rate / SPECTROGRAM_NPERSEG
    top = min(SPECTROGRAM_TOP_HZ, sample_rate / 2)
    return bin_hz, int(np.floor(top / bin_hz + 1e-9)) + 1


def _band_html(name: str, labels: np.ndarray) -> str:
    """One row of coloured segments, frame k's label over [k, k + 1) windows (as the cursor's time)."""
    labels = np.clip(np.asarray(labels), 0, len(LABEL_NAMES) - 1)
    edges = np.concatenate(([0], np.flatnonzero(np.diff(labels)) + 1, [len(labels)]))
    cells = "".join(
        f'<div class="seg" title="{LABEL_NAMES[labels[a]]}" style="width:{100 * (b - a) / len(labels):.4f}%;'
        f'background:{LABEL_COLORS[labels[a]]}"></div>'
        for a, b in zip(edges[:-1], edges[1:], strict=True)
    )
    name = html.escape(name)
    return f'<div class="bandname">{name}</div><div class="band" data-band="{name}">{cells}</div>'


def _write_video(path: Path, frames: np.ndarray) -> None:
    """(T, H, W, 3) uint8 frames at FPS -> VP9 WebM (plays in every current browser)."""
    import av

    t, h, w, _ = frames.shape
    even = frames[:, : h - h % 2, : w - w % 2]
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libvpx-vp9", rate=FPS)
        stream.width, stream.height, stream.pix_fmt = even.shape[2], even.shape[1], "yuv420p"
        for img in even:
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)


def _write_wav(path: Path, audio: np.ndarray, sample_rate: int) -> None:
    from scipy.io import wavfile

    pcm = np.clip(np.asarray(audio, dtype=np.float64), -1.0, 1.0)
    wavfile.write(path, sample_rate, (pcm * 32767).astype(np.int16))


def _write_spectrogram(path: Path, audio: np.ndarray, sample_rate: int) -> None:
    """The spectrogram alone, edge to edge, so x in the image is time from 0 to the episode's end."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.signal import spectrogram

    _, _, sxx = spectrogram(audio, fs=sample_rate, nperseg=SPECTROGRAM_NPERSEG, noverlap=3 * SPECTROGRAM_NPERSEG // 4)
    level = 10 * np.log10(sxx[: _spectrogram_rows(sample_rate)[1]] + 1e-12)
    top = np.percentile(level, 99.5)
    fig = plt.figure(figsize=(SPECTROGRAM_PX[0] / 100, SPECTROGRAM_PX[1] / 100), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(level, origin="lower", aspect="auto", cmap="magma", vmin=top - 80, vmax=top, interpolation="nearest")
    ax.axis("off")
    fig.savefig(path, dpi=100)
    plt.close(fig)


_STYLE = """<style>
body { font: 14px sans-serif; margin: 1.5em; } table { border-collapse: collapse; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: left; }
.timeline { position: relative; width: WIDTHpx; } .timeline img { display: block; width: 100%; height: HEIGHTpx; }
.overlay { position: absolute; top: 0; left: 0; width: 100%; height: HEIGHTpx; pointer-events: none; }
.band { display: flex; height: 18px; width: 100%; } .seg { height: 100%; }
.bandname { font-size: 11px; margin-top: 4px; }
#cursor { position: absolute; top: 0; bottom: 0; width: 2px; background: #00e676; left: 0; pointer-events: none; }
.key { display: inline-block; width: 12px; height: 12px; margin: 0 4px 0 12px; vertical-align: middle; }
video { image-rendering: pixelated; width: 256px; }
</style>""".replace("WIDTH", str(SPECTROGRAM_PX[0])).replace("HEIGHT", str(SPECTROGRAM_PX[1]))

_PAGE = (
    """<!doctype html><html><head><meta charset="utf-8"><title>{title}</title>"""
    + _STYLE.replace("{", "{{").replace("}", "}}")
    + """</head>
<body data-played="0">
<h1>{title}</h1>
<p><video id="video" src="{stem}.webm" muted playsinline></video></p>
<p><audio id="audio" src="{stem}.wav" controls preload="auto"></audio></p>
<div class="timeline" id="timeline"><img src="{stem}_spectrogram.png" alt="spectrogram">{overlay}{bands}
<div id="cursor"></div></div>
<p>{legend}</p>
<table>{meta}</table>
<script>
const DURATION = {duration};
const audio = document.getElementById("audio"), video = document.getElementById("video");
const cursor = document.getElementById("cursor"), timeline = document.getElementById("timeline");
function follow() {{
  const t = audio.currentTime;
  cursor.style.left = (100 * Math.min(t / DURATION, 1)) + "%";
  if (Math.abs(video.currentTime - t) > 0.1) video.currentTime = t;
  document.body.dataset.played = t.toFixed(3);
  if (!audio.paused) requestAnimationFrame(follow);
}}
audio.addEventListener("play", () => {{ video.play().catch(() => {{}}); follow(); }});
audio.addEventListener("pause", () => video.pause());
audio.addEventListener("timeupdate", follow);
audio.addEventListener("seeked", follow);
timeline.addEventListener("click", (e) => {{
  const box = timeline.getBoundingClientRect();
  audio.currentTime = DURATION * (e.clientX - box.left) / box.width;
}});
if (new URLSearchParams(location.search).has("autoplay")) {{
  audio.play().then(() => {{ document.body.dataset.playing = "yes"; }})
       .catch((err) => {{ document.body.dataset.playError = String(err); }});
}}
</script>
</body></html>
"""
)
