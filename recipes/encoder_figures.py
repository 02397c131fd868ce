r"""Encoder figures of the paper, as PNGs, from one command:

  gradcam.png  Grad-CAM heatmaps over held-out frames for UCMR, a ResNet50 and a simple CNN (Figs. 1, 4)
  tsne.png     t-SNE of held-out representations, colour = audio class, x = human, o = robot (Fig. 5)
  figures.json linear-probe accuracy of each encoder's frozen features on the same held-out frames, for
               the audio class and for the performer (balanced; 50 % = the features do not tell who performs)

    ucmr-encoder-figures --encoder_path outputs/encoder_cpu/encoder --dataset.synthetic=true
    ucmr-encoder-figures --encoder_path outputs/encoder_cpu/encoder --dataset.root DATA \
        --resnet50_weights weights/resnet50-11ad3fa6.pth

Pass the same --dataset.* and --holdout.* as for training so the held-out episodes are the same. The baselines are
not trained on the task (as in the paper): the ResNet50 uses local ImageNet weights if given (random
init otherwise, said in the figure), the simple CNN is randomly initialised. Each baseline's Grad-CAM
target is a linear probe fitted on its frozen features, UCMR's is its own classification module.
Images are drawn with PIL (no matplotlib dependency).
"""

from __future__ import annotations

from data_tools import cli
from data_tools.cli import run_cli

# isort: split

import json
import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from PIL import Image, ImageDraw, ImageFont
from sklearn.manifold import TSNE
from sklearn.metrics import balanced_accuracy_score

from recipes.train_encoder import EncoderDataConfig
from ucmr_policy.constants import HUMAN, LABEL_NAMES, NUM_CLASSES, PERFORMER_NAMES
from ucmr_policy.encoders.base import ImageEncoder, images_from_hwc
from ucmr_policy.encoders.data import EncoderTrainingSet
from ucmr_policy.encoders.evaluate import extract_features, fit_linear_probe
from ucmr_policy.encoders.factory import make_encoder
from ucmr_policy.encoders.gradcam import grad_cam, probe_as_linear
from ucmr_policy.encoders.train import HoldoutConfig

CLASS_COLOURS = ((70, 110, 200), (40, 160, 70), (215, 50, 50))  # noise, pour in, pour out


@dataclass
class FiguresConfig:
    encoder_path: str = "outputs/encoder_cpu/encoder"  # trained UCMR: local dir or Hub repo id
    dataset: EncoderDataConfig = field(default_factory=EncoderDataConfig)  # the training run's frames ...
    holdout: HoldoutConfig = field(default_factory=HoldoutConfig)  # ... and its held-out episodes
    resnet50_weights: str | None = None  # optional local torchvision ImageNet file
    resnet50_image_size: int = 224
    simple_cnn_image_size: int = 84
    n_frames: int = 6  # Grad-CAM rows: one per (class, performer) where available
    max_probe_frames: int = 600  # train frames used to fit the baselines' probes
    max_tsne_frames: int = 500
    cell: int = 160  # pixel size of one Grad-CAM tile
    out_dir: str = "results/figures"
    seed: int = 0


def _font(size: int):
    return ImageFont.load_default(size=size)


def _pick_frames(held, n: int, rng) -> np.ndarray:
    picks = []
    for c in range(NUM_CLASSES):
        for p in PERFORMER_NAMES:
            rows = np.flatnonzero((held.audio_label == c) & (held.performer == p))
            if len(rows):
                picks.append(rng.choice(rows))
    rest = np.setdiff1d(np.arange(len(held)), picks)
    picks += list(rng.choice(rest, size=max(0, n - len(picks)), replace=False))
    return np.array(picks[:n])


def _overlay(frame: np.ndarray, cam: np.ndarray, cell: int) -> np.ndarray:
    frame = cv2.resize(frame, (cell, cell), interpolation=cv2.INTER_LINEAR)
    heat = cv2.applyColorMap((255 * cv2.resize(cam, (cell, cell))).astype(np.uint8), cv2.COLORMAP_JET)
    return (0.5 * frame + 0.5 * heat[..., ::-1]).astype(np.uint8)


def gradcam_figure(frames, labels, performers, cams: dict[str, tuple[np.ndarray, np.ndarray]], cell: int) -> Image:
    cols = ["frame", *cams]
    head, left = 40, 8
    img = Image.new("RGB", (left + len(cols) * (cell + 6), head + len(frames) * (cell + 22)), "white")
    draw = ImageDraw.Draw(img)
    for j, name in enumerate(cols):
        draw.text((left + j * (cell + 6), 6), name, fill="black", font=_font(13))
    for i, frame in enumerate(frames):
        y = head + i * (cell + 22)
        img.paste(Image.fromarray(cv2.resize(frame, (cell, cell))), (left, y))
        caption = f"{LABEL_NAMES[labels[i]]}, {PERFORMER_NAMES[performers[i]]}"
        draw.text((left, y + cell + 2), caption, fill="black", font=_font(12))
        for j, (maps, targets) in enumerate(cams.values(), start=1):
            x = left + j * (cell + 6)
            img.paste(Image.fromarray(_overlay(frame, maps[i], cell)), (x, y))
            draw.text((x, y + cell + 2), f"explains: {LABEL_NAMES[targets[i]]}", fill="black", font=_font(12))
    return img


def tsne_figure(embeddings: dict[str, np.ndarray], labels, performers, size: int = 420) -> Image:
    pad, head, foot = 24, 30, 40
    img = Image.new("RGB", (len(embeddings) * (size + pad) + pad, size + head + foot), "white")
    draw = ImageDraw.Draw(img)
    for k, (name, xy) in enumerate(embeddings.items()):
        x0 = pad + k * (size + pad)
        draw.rectangle([x0, head, x0 + size, head + size], outline=(160, 160, 160))
        draw.text((x0, 6), name, fill="black", font=_font(13))
        lo, hi = xy.min(0), xy.max(0)
        pts = (xy - lo) / np.maximum(hi - lo, 1e-8) * (size - 20) + 10
        for (px, py), c, p in zip(pts, labels, performers, strict=True):
            px, py, col, r = x0 + px, head + py, CLASS_COLOURS[c], 4
            if p == HUMAN:  # x
                draw.line([px - r, py - r, px + r, py + r], fill=col, width=2)
                draw.line([px - r, py + r, px + r, py - r], fill=col, width=2)
            else:  # o
                draw.ellipse([px - r, py - r, px + r, py + r], outline=col, width=2)
    y = head + size + 12
    x = pad
    for c, name in enumerate(LABEL_NAMES):
        draw.rectangle([x, y + 2, x + 12, y + 14], fill=CLASS_COLOURS[c])
        draw.text((x + 18, y), name, fill="black", font=_font(13))
        x += 110
    draw.text((x + 20, y), "x = human performer    o = robot performer", fill="black", font=_font(13))
    return img


def figure_encoders(cfg: FiguresConfig) -> dict[str, tuple[ImageEncoder, torch.nn.Module | None]]:
    """name -> (encoder, its Grad-CAM head): UCMR's own classifier; None = a probe on frozen features."""
    ucmr = make_encoder("ucmr", path=cfg.encoder_path).eval()
    resnet = make_encoder("resnet50", pretrained_path=cfg.resnet50_weights, image_size=cfg.resnet50_image_size)
    return {
        "UCMR": (ucmr, ucmr.classifier),
        "ResNet50" + ("" if cfg.resnet50_weights else " (random init)"): (resnet, None),
        "simple CNN (random init)": (make_encoder("simple_cnn", image_size=cfg.simple_cnn_image_size), None),
    }


def probe_and_embed(enc: ImageEncoder, train: EncoderTrainingSet, held: EncoderTrainingSet, seed: int):
    """Linear probes on frozen features of `train` (audio class; performer), scored on `held`, and the
    t-SNE of `held`'s features: (scores, the audio-class probe, (N, 2) embedding)."""
    device = torch.device("cpu")
    enc.eval()
    feats = {
        split: extract_features(
            enc, images_from_hwc(ds.images), torch.as_tensor(ds.performer), None, device, batch_size=64
        )
        for split, ds in (("held", held), ("train", train))
    }
    probe = fit_linear_probe(feats["train"], train.audio_label)
    who = fit_linear_probe(feats["train"], train.performer)  # how much of "who performs" the features keep
    scores = {
        "probe_heldout_acc_unmixed": float((probe.predict(feats["held"]) == held.audio_label).mean()),
        "performer_probe_heldout_balanced_acc": float(
            balanced_accuracy_score(held.performer, who.predict(feats["held"]))
        ),
    }
    perplexity = float(min(30, max(5, len(held) // 4)))
    embedding = TSNE(2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(feats["held"])
    return scores, probe, embedding


def run(cfg: FiguresConfig, argv: list[str]) -> dict:
    """Grad-CAM and t-SNE figures of every encoder on held-out frames, plus their probe scores."""
    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)
    data = cfg.dataset.load().validate()
    train, held = data.split_by_episode(cfg.holdout.fraction, cfg.holdout.seed)
    probe_rows = rng.choice(len(train), size=min(cfg.max_probe_frames, len(train)), replace=False)
    shown = rng.choice(len(held), size=min(cfg.max_tsne_frames, len(held)), replace=False)
    frames = _pick_frames(held, cfg.n_frames, rng)
    probe_frames, shown_frames = train.subset(probe_rows), held.subset(shown)
    cams, embeds, summary = {}, {}, {}
    for name, (enc, head) in figure_encoders(cfg).items():
        logging.info("encoding with %s", name)
        summary[name], probe, embeds[name] = probe_and_embed(enc, probe_frames, shown_frames, cfg.seed)
        head = head if head is not None else probe_as_linear(probe)
        cams[name] = grad_cam(enc, head, images_from_hwc(held.images[frames]))
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    gradcam_figure(held.images[frames], held.audio_label[frames], held.performer[frames], cams, cfg.cell).save(
        out / "gradcam.png"
    )
    tsne_figure(embeds, shown_frames.audio_label, shown_frames.performer).save(out / "tsne.png")
    summary = {
        "encoder_path": cfg.encoder_path,
        "n_heldout_shown": len(shown),
        "encoders": summary,
        "files": [str(out / "gradcam.png"), str(out / "tsne.png")],
        "command": cli.command_line("ucmr-encoder-figures", argv),
    }
    (out / "figures.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))
    return summary


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    return run_cli(FiguresConfig, lambda cfg: run(cfg, argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
