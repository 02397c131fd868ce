"""`ucmr-inspect`: look at a dataset rather than read it.

    ucmr-inspect --root outputs/datasets/water
    ucmr-inspect --repo_id me/ucmr_water --episodes '[0,3]'

Writes to --out (default `<root>_inspect/`, outside the dataset): `summary.json` and `summary.md`
(per episode: kind, performer, outcome, length, label shares, labeler agreement with the simulator,
share of frames where the listener heard a resonance; per label: count and mean formant features), and
one PNG per episode: a strip of frames over a spectrogram of the episode's sound with the listener's
resonance (`observation.resonance_hz`) drawn on it, and bands showing the labeler's classes (and the
simulator's ground truth when there is one) under it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from data_tools.dataset import open_dataset, read_columns, read_episode_columns, resolve_root, validate_dataset
from data_tools.schema import read_dataset_meta, read_episode_records
from ucmr_policy.audio.formants import FORMANT_FEATURE_NAMES
from ucmr_policy.constants import (
    AUDIO_KEY,
    FORMANTS_KEY,
    FPS,
    GT_LABEL_KEY,
    IMAGE_KEY,
    LABEL_KEY,
    LABEL_NAMES,
    RESONANCE_KEY,
    WINDOW_S,
)

LABEL_COLORS = ("#9e9e9e", "#1e88e5", "#e53935")  # noise grey, pour-in blue, pour-out red
RESONANCE_COLOR = "#00e5ff"  # the listener's resonance over the spectrogram (cyan: apart from magma and the labels)


@dataclass
class InspectConfig:
    root: str | None = None
    repo_id: str | None = None
    out: str | None = None
    episodes: list[int] | None = None  # default: all (up to max_pngs PNGs)
    max_pngs: int = 50
    n_frames: int = 8  # frames in each PNG's strip
    png: bool = True
    html: bool = False  # also a static page per episode: video, audio player, spectrogram, bands, cursor


def summarize(root: str | Path) -> dict:
    """Per-episode and per-label statistics from the parquet columns (no video decoding)."""
    root = Path(root)
    cols = read_columns(root, ["episode_index", LABEL_KEY, GT_LABEL_KEY, FORMANTS_KEY, RESONANCE_KEY])
    records = {r.episode_index: r for r in read_episode_records(root)}
    episodes = []
    for ep in np.unique(cols["episode_index"]):
        sel = cols["episode_index"] == ep
        lab, gt, hz = cols[LABEL_KEY][sel], cols[GT_LABEL_KEY][sel], cols[RESONANCE_KEY][sel].reshape(-1)
        r = records.get(int(ep))
        known = gt >= 0
        episodes.append(
            {
                "episode_index": int(ep),
                "kind": r.kind if r else None,
                "performer": r.performer if r else None,
                "outcome": r.outcome if r else None,
                "success": r.success if r else None,
                "source": r.source if r else None,
                "frames": int(sel.sum()),
                "seconds": float(sel.sum() / FPS),
                "in_target_ml": r.in_target_ml if r else None,
                "spilled_ml": r.spilled_ml if r else None,
                "label_share": {LABEL_NAMES[c]: float(np.mean(lab == c)) for c in range(len(LABEL_NAMES))},
                "labeler_agreement": float(np.mean(lab[known] == gt[known])) if known.any() else None,
                "resonance_heard_share": float(np.mean(hz > 0)),
            }
        )
    labels = {}
    for c, name in enumerate(LABEL_NAMES):
        sel = cols[LABEL_KEY] == c
        mean = cols[FORMANTS_KEY][sel].mean(axis=0) if sel.any() else np.full(len(FORMANT_FEATURE_NAMES), np.nan)
        labels[name] = {
            "frames": int(sel.sum()),
            "mean_features": {
                n: (None if np.isnan(v) else float(v)) for n, v in zip(FORMANT_FEATURE_NAMES, mean, strict=True)
            },
        }
    meta = read_dataset_meta(root)
    acc = ((meta.get("labeler") or {}).get("accuracy_vs_simulator") or {}).get("all", {}).get("accuracy")
    return {
        "root": str(root),
        "episodes": episodes,
        "labels": labels,
        "frames": int(len(cols["index"])),
        "labeler_accuracy": acc,
    }


def summary_markdown(summary: dict) -> str:
    lines = [
        f"# {summary['root']}",
        "",
        f"{len(summary['episodes'])} episodes, {summary['frames']} frames; "
        f"labeler accuracy vs simulator: {summary['labeler_accuracy']}",
        "",
        "| ep | kind | performer | outcome | success | frames | noise | pour-in | pour-out | agreement "
        "| resonance heard |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in summary["episodes"]:
        s = e["label_share"]
        agree = "-" if e["labeler_agreement"] is None else f"{e['labeler_agreement']:.3f}"
        lines.append(
            f"| {e['episode_index']} | {e['kind']} | {e['performer']} | {e['outcome'] or '-'} | "
            f"{'-' if e['success'] is None else e['success']} | {e['frames']} | {s['noise']:.2f} | "
            f"{s['pour_in']:.2f} | {s['pour_out']:.2f} | {agree} | {e['resonance_heard_share']:.2f} |"
        )
    lines += [
        "",
        "| label | frames | f1 (Hz) | b1 (Hz) | energy (dB) | centroid (Hz) |",
        "|---|---|---|---|---|---|",
    ]
    for name, d in summary["labels"].items():
        m = d["mean_features"]
        cells = ["-" if m[k] is None else f"{m[k]:.0f}" for k in ("f1", "b1", "energy_db", "centroid_hz")]
        lines.append(f"| {name} | {d['frames']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def episode_png(
    root: str | Path,
    episode_index: int,
    path: str | Path,
    *,
    n_frames: int = 8,
    dataset=None,
    sample_rate: int | None = None,
) -> Path:
    """Frames strip + spectrogram (with the listener's resonance) and label bands for one episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = Path(root)
    cols = read_episode_columns(root, episode_index, [AUDIO_KEY, LABEL_KEY, GT_LABEL_KEY, RESONANCE_KEY])
    t = len(cols["frame_index"])
    if t == 0:
        raise ValueError(f"episode {episode_index} has no frames")
    audio = cols[AUDIO_KEY].reshape(-1)  # consecutive windows tile the episode's sound
    sr = sample_rate or int(round(cols[AUDIO_KEY].shape[1] / WINDOW_S))
    picks = np.unique(np.linspace(0, t - 1, min(n_frames, t)).astype(int))
    if dataset is None:
        dataset = open_dataset(root=root)
    start = int(dataset.meta.episodes[episode_index]["dataset_from_index"])
    frames = [dataset[start + int(i)][IMAGE_KEY].permute(1, 2, 0).numpy() for i in picks]
    has_gt = bool(np.any(cols[GT_LABEL_KEY] >= 0))
    rows = 4 if has_gt else 3
    fig = plt.figure(figsize=(12, 6.5 if has_gt else 6))
    grid = fig.add_gridspec(rows, len(picks), height_ratios=[2.2, 3, 0.35, 0.35][:rows], hspace=0.35)
    for j, (i, img) in enumerate(zip(picks, frames, strict=True)):
        ax = fig.add_subplot(grid[0, j])
        ax.imshow(np.clip(img, 0, 1))
        ax.set_title(f"{i / FPS:.1f} s", fontsize=8)
        ax.axis("off")
    spec_ax = fig.add_subplot(grid[1, :])
    _draw_spectrogram(spec_ax, audio, sr, t)
    heard = _draw_resonance(spec_ax, cols[RESONANCE_KEY].reshape(-1))
    bands = [("labeler", cols[LABEL_KEY])] + ([("simulator", cols[GT_LABEL_KEY])] if has_gt else [])
    for r, (name, labels) in enumerate(bands):
        _draw_label_band(fig.add_subplot(grid[2 + r, :]), name, labels, last=r == len(bands) - 1)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in LABEL_COLORS]
    names = list(LABEL_NAMES)
    if heard:
        handles.append(plt.Line2D([], [], color=RESONANCE_COLOR, marker=".", linestyle=""))
        names.append("resonance heard (listener)")
    fig.legend(handles, names, loc="lower right", ncol=len(names), fontsize=8, frameon=False)
    fig.suptitle(_episode_title(root, episode_index), fontsize=11)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path


def _draw_spectrogram(ax, audio: np.ndarray, sample_rate: int, n_frames: int) -> None:
    from scipy.signal import spectrogram

    f, tt, sxx = spectrogram(audio, fs=sample_rate, nperseg=1024, noverlap=768)
    keep = f <= min(16000, sample_rate / 2)
    ax.pcolormesh(
        tt,
        f[keep] / 1000,
        10 * np.log10(sxx[keep] + 1e-12),
        shading="auto",
        cmap="magma",
        vmin=-130,
        vmax=-30,
    )
    ax.set_ylabel("kHz")
    ax.set_xlim(0, n_frames * WINDOW_S)
    ax.set_xticklabels([])


def resonance_points(resonance_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(times s, Hz) of the frames where a resonance was heard; frame k at the middle of its window,
    which spans [k, k + 1) windows of the episode's tiled sound (zeros, none heard, are skipped)."""
    hz = np.asarray(resonance_hz, np.float64).reshape(-1)
    heard = np.flatnonzero(hz > 0)
    return (heard + 0.5) * WINDOW_S, hz[heard]


def _draw_resonance(ax, resonance_hz: np.ndarray) -> bool:
    """The listener's resonance as points on the spectrogram (kHz axis); False where none was heard."""
    times, hz = resonance_points(resonance_hz)
    if len(times):
        ax.plot(times, hz / 1000, ".", color=RESONANCE_COLOR, markersize=3)
    return bool(len(times))


def _draw_label_band(ax, name: str, labels: np.ndarray, *, last: bool) -> None:
    """One row of label colours: frame k's label spans [(k - 1), k) * WINDOW_S, under its window's sound."""
    from matplotlib.colors import ListedColormap

    t = len(labels)
    ax.imshow(
        np.clip(labels, 0, len(LABEL_NAMES) - 1)[None, :],
        aspect="auto",
        cmap=ListedColormap(LABEL_COLORS),
        vmin=0,
        vmax=len(LABEL_NAMES) - 1,
        extent=(-WINDOW_S, (t - 1) * WINDOW_S, 0, 1),
        interpolation="nearest",
    )
    ax.set_xlim(0, t * WINDOW_S)
    ax.set_yticks([])
    ax.set_ylabel(name, rotation=0, ha="right", va="center", fontsize=8)
    if last:
        ax.set_xlabel("time (s)")
    else:
        ax.set_xticklabels([])


def _episode_title(root: Path, episode_index: int) -> str:
    record = {r.episode_index: r for r in read_episode_records(root)}.get(episode_index)
    title = f"episode {episode_index}"
    if record is not None:
        title += (
            f": {record.kind}, {record.performer}"
            + (f", scripted outcome {record.outcome}" if record.outcome else "")
            + (f", judged success={record.success}" if record.success is not None else "")
            + (f", {record.source}" if record.source != "sim" else "")
        )
    return title


def inspect(cfg: InspectConfig) -> dict:
    root = resolve_root(cfg.root, cfg.repo_id)
    validate_dataset(root, min_label_classes=1, require_finalized=False)
    out = Path(cfg.out) if cfg.out else root.with_name(root.name + "_inspect")
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(root)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "summary.md").write_text(summary_markdown(summary))
    pngs = []
    if cfg.png:
        dataset = open_dataset(root=root)
        wanted = cfg.episodes if cfg.episodes is not None else [e["episode_index"] for e in summary["episodes"]]
        from tqdm.auto import tqdm

        for ep in tqdm(wanted[: cfg.max_pngs], desc="inspect", unit="png"):
            pngs.append(
                str(episode_png(root, ep, out / f"episode_{ep:05d}.png", n_frames=cfg.n_frames, dataset=dataset))
            )
    summary["out"] = str(out)
    summary["pngs"] = pngs
    summary["html"] = [str(p) for p in write_html(root, out / "html", summary, cfg)] if cfg.html else []
    return summary


def write_html(root: Path, out: Path, summary: dict, cfg: InspectConfig) -> list[Path]:
    """`inspect_html` pages for the wanted episodes (up to max_pngs) and the index linking them."""
    from tqdm.auto import tqdm

    from data_tools.inspect_html import write_episode_page, write_index

    dataset = open_dataset(root=root)
    meta = read_dataset_meta(root)
    sample_rate = int(meta["sample_rate"])
    records = {r.episode_index: r for r in read_episode_records(root)}
    labeler = meta.get("labeler") or {}
    by_index = {e["episode_index"]: e for e in summary["episodes"]}
    wanted = cfg.episodes if cfg.episodes is not None else list(by_index)
    pages = []
    for ep in tqdm(wanted[: cfg.max_pngs], desc="inspect html", unit="page"):
        cols = read_episode_columns(root, ep, [AUDIO_KEY, LABEL_KEY, GT_LABEL_KEY, RESONANCE_KEY])
        start = int(dataset.meta.episodes[ep]["dataset_from_index"])
        frames = np.stack([
            (dataset[start + i][IMAGE_KEY].permute(1, 2, 0).numpy() * 255).round().clip(0, 255).astype(np.uint8)
            for i in range(len(cols["frame_index"]))
        ])  # fmt: skip
        bands = [("labeler", cols[LABEL_KEY])]
        if np.any(cols[GT_LABEL_KEY] >= 0):
            bands.append(("simulator", cols[GT_LABEL_KEY]))
        record = records.get(ep)
        recorded = {k: v for k, v in vars(record).items() if v is not None} if record else {}
        metadata = {**by_index[ep], **recorded, "labeler version": labeler.get("version"),
                    "labeler kinds found": labeler.get("kinds_found")}  # fmt: skip
        pages.append(write_episode_page(out, by_index[ep], frames, cols[AUDIO_KEY].reshape(-1), sample_rate,
                                        bands, metadata, resonance_hz=cols[RESONANCE_KEY].reshape(-1)))  # fmt: skip
    write_index(out, summary, pages)
    return pages


def main(argv: list[str] | None = None) -> int:
    from data_tools.cli import run_cli

    def body(cfg: InspectConfig) -> None:
        summary = inspect(cfg)
        print(summary_markdown(summary))
        keys = {"out": summary["out"], "pngs": len(summary["pngs"]), "html_pages": len(summary["html"]),
                "episodes": len(summary["episodes"]), "labeler_accuracy": summary["labeler_accuracy"]}  # fmt: skip
        print(json.dumps(keys))

    return run_cli(InspectConfig, body, argv)


if __name__ == "__main__":
    raise SystemExit(main())
