"""Held-out proxy-task accuracy (Table I): the UCMR classifier head, or a linear probe on frozen features."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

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
        x = F.interpolate(t[i:i + chunk].float(), size=(size, size), mode="bilinear", antialias=True,
                          align_corners=False)
        out.append(x.round().clamp(0, 255).to(torch.uint8))
    return torch.cat(out)


@torch.no_grad()
def encode_dataset(fn, images: torch.Tensor, performer: torch.Tensor, mixup: TaskPerformerMixup | None,
                   device, batch_size: int = 256) -> torch.Tensor:
    """Apply `fn` (features or logits) to every image, mixed with a fixed draw if `mixup` is given."""
    gen = torch.Generator(device=device).manual_seed(EVAL_MIX_SEED)
    outs = []
    for i in range(0, len(images), batch_size):
        x = images[i:i + batch_size].to(device)
        x = mixup(x, performer[i:i + batch_size].to(device), generator=gen) if mixup is not None else x
        outs.append(fn(x).float().cpu())
    return torch.cat(outs)


def classifier_accuracy(model, images, performer, labels, mixup, device, batch_size: int = 256) -> float:
    """Accuracy of the UCMR classification module on (mixed, if `mixup`) images."""
    was_training = model.training
    model.eval()
    logits = encode_dataset(model.logits, images, performer, mixup, device, batch_size)
    model.train(was_training)
    return float((logits.argmax(1) == torch.as_tensor(labels)).float().mean())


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

    probe = make_pipeline(StandardScaler(), LogisticRegression(max_iter=3000, C=1.0, random_state=seed))
    return probe.fit(train_feats, train_labels)


def linear_probe_accuracy(encoder, train, held, train_mixup, held_mixup, size: int, device, seed: int = 0) -> float:
    """Fit a probe on the train split's (mixed) features, score it on the held-out episodes."""
    tr_img, he_img = to_model_tensor(train.images, size), to_model_tensor(held.images, size)
    tr = extract_features(encoder, tr_img, torch.as_tensor(train.performer), train_mixup, device)
    he = extract_features(encoder, he_img, torch.as_tensor(held.performer), held_mixup, device)
    probe = fit_linear_probe(tr, train.audio_label, seed)
    return float((probe.predict(he) == held.audio_label).mean())
