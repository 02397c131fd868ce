"""Grad-CAM (Selvaraju et al. 2017) for any ImageEncoder, to show where an encoder looks (paper Figs. 1, 4).

The class score comes from a linear head on the encoder's features: UCMR's own classification
module, or a linear probe fitted on a baseline's frozen features, so every encoder is asked the same
question ("which audio class is this frame?").
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ucmr_policy.encoders.base import ImageEncoder


def probe_as_linear(probe) -> nn.Linear:
    """sklearn StandardScaler + LogisticRegression pipeline -> an equivalent torch Linear on raw features."""
    scaler, lr = probe[0], probe[-1]
    w = lr.coef_ / scaler.scale_[None, :]
    b = lr.intercept_ - (w * scaler.mean_[None, :]).sum(1)
    layer = nn.Linear(w.shape[1], w.shape[0])
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor(w, dtype=torch.float32))
        layer.bias.copy_(torch.as_tensor(b, dtype=torch.float32))
    return layer


def grad_cam(
    encoder: ImageEncoder, head: nn.Module, images: torch.Tensor, target: torch.Tensor | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Heatmaps (B, H, W) in [0, 1] at the input resolution, and the class each map explains.

    `images` uint8 or [0,1] float (B,3,H,W); `target` = class per image (default: the predicted one).
    """
    encoder.eval()
    head = head.to(images.device).eval()
    x = (images.float() / 255.0 if images.dtype == torch.uint8 else images.float()).requires_grad_(True)
    store = {}
    hook = encoder.gradcam_layer().register_forward_hook(lambda m, i, o: store.__setitem__("act", o))
    try:
        with torch.enable_grad():
            logits = head(encoder(x))
            target = logits.argmax(1) if target is None else target.to(logits.device)
            score = logits.gather(1, target[:, None]).sum()
            act = store["act"]
            grad = torch.autograd.grad(score, act)[0]
    finally:
        hook.remove()
    cam = F.relu((grad.mean(dim=(2, 3), keepdim=True) * act).sum(1, keepdim=True))
    cam = F.interpolate(cam, size=images.shape[-2:], mode="bilinear", align_corners=False)[:, 0]
    lo, hi = cam.amin(dim=(1, 2), keepdim=True), cam.amax(dim=(1, 2), keepdim=True)
    cam = (cam - lo) / (hi - lo).clamp_min(1e-8)
    return cam.detach().cpu().numpy(), target.cpu().numpy()
