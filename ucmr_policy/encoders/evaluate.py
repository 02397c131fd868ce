"""Held-out proxy-task accuracy (Table I): the UCMR classifier head, or a linear probe on frozen features."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ucmr_policy.constants import PERFORMER_NAMES
from ucmr_policy.encoders.base import ImageEncoder, images_from_hwc
from ucmr_policy.encoders.mixup import TaskPerformerMixup

EVAL_MIX_SEED = 1234  # fixed draw of aux partners / lam, so every model sees the same mixed test set


def to_model_tensor(images_hwc: np.ndarray, size: int, chunk: int = 256) -> torch.Tensor:
    """(N,H,W,3) uint8 -> (N,3,size,size) uint8, resized once so training never resizes per step."""
    t = images_from_hwc(images_hwc)
    if t.shape[-2:] == (size, size):
        return t
    out = []
    for i in range(0, len(t), chunk):
        x = F.interpolate(
            t[i : i + chunk].float(), size=(size, size), mode="bilinear", antialias=True, align_corners=False
        )
        out.append(x.round().clamp(0, 255).to(torch.uint8))
    return torch.cat(out)


@torch.no_grad()
def encode_dataset(
    fn,
    images: torch.Tensor,
    performer: torch.Tensor,
    mixup: TaskPerformerMixup | None,
    device,
    batch_size: int = 256,
) -> torch.Tensor:
    """Apply `fn` (features or logits) to every image, mixed with a fixed draw if `mixup` is given."""
    gen = torch.Generator(device=device).manual_seed(EVAL_MIX_SEED)
    outs = []
    for i in range(0, len(images), batch_size):
        x = images[i : i + batch_size].to(device)
        x = mixup(x, performer[i : i + batch_size].to(device), generator=gen) if mixup is not None else x
        outs.append(fn(x).float().cpu())
    return torch.cat(outs)


def classifier_predictions(model, images, performer, mixup, device, batch_size: int = 256) -> np.ndarray:
    """Classes the UCMR classification module predicts for (mixed, if `mixup`) images."""
    was_training = model.training
    model.eval()
    logits = encode_dataset(model.logits, images, performer, mixup, device, batch_size)
    model.train(was_training)
    return logits.argmax(1).numpy()


def heldout_accuracy(predictions: dict[str, np.ndarray], labels: np.ndarray) -> dict:
    """{"heldout_acc_<key>": accuracy} for each set of predictions (e.g. "mixed", "unmixed"), plus n_heldout."""
    labels = np.asarray(labels)
    return {f"heldout_acc_{k}": float((v == labels).mean()) for k, v in predictions.items()} | {
        "n_heldout": len(labels)
    }


def heldout_accuracy_by_performer(
    predictions: dict[str, np.ndarray], labels: np.ndarray, performer: np.ndarray
) -> dict[str, float]:
    """{"heldout_acc_<key>_<performer>": accuracy} on each performer's held-out frames."""
    labels, performer = np.asarray(labels), np.asarray(performer)
    out = {}
    for code in np.unique(performer):
        sel = performer == code
        for key, pred in predictions.items():
            out[f"heldout_acc_{key}_{PERFORMER_NAMES[int(code)]}"] = float(
                (np.asarray(pred)[sel] == labels[sel]).mean()
            )
    return out


def extract_features(encoder: ImageEncoder, images, performer, mixup, device, batch_size: int = 256) -> np.ndarray:
    was_training = encoder.training
    encoder.eval()
    feats = encode_dataset(encoder, images, performer, mixup, device, batch_size)
    encoder.train(was_training)
    return feats.numpy()


def fit_linear_probe(train_feats: np.ndarray, train_labels: np.ndarray, seed: int = 0):
    """Multinomial logistic regression on standardised frozen features (the SimSiam linear-eval idea)."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    probe = make_pipeline(StandardScaler(), LogisticRegression(max_iter=3000, random_state=seed))
    return probe.fit(train_feats, train_labels)


def linear_probe_predictions(
    encoder,
    train_images,
    train_perf,
    train_labels,
    held_images,
    held_perf,
    mixup,
    device,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Fit a probe on frozen features of the mixed train frames; predict mixed and unmixed held-out frames."""
    tr = extract_features(encoder, train_images, train_perf, mixup, device)
    probe = fit_linear_probe(tr, np.asarray(train_labels), seed)
    return {
        key: probe.predict(extract_features(encoder, held_images, held_perf, mix, device))
        for key, mix in (("mixed", mixup), ("unmixed", None))
    }
