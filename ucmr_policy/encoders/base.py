"""The one image-encoder interface every encoder (UCMR, ResNet50, simple CNN, later EC2 / R3M) shares.

Encoders implement it here; `ucmr_policy.encoders.factory` builds them by name.

Input contract of `ImageEncoder.forward(images)`:
  * shape (B, 3, H, W), channels first, RGB, any H and W (the encoder resizes to its own size);
  * dtype uint8 in [0, 255], or floating point in [0, 1];
  * output (B, feature_dim) float32 features.
A LeRobot frame (H, W, 3) uint8 is turned into this with `images_from_hwc`.
"""

from __future__ import annotations

import logging
import warnings

import numpy as np
import torch
import torch.fx
import torch.nn.functional as F
from torch import nn

logger = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def images_from_hwc(images: np.ndarray | torch.Tensor) -> torch.Tensor:
    """(B, H, W, 3) or (H, W, 3) uint8 frames -> (B, 3, H, W) uint8 tensor."""
    t = torch.as_tensor(images)
    if t.ndim == 3:
        t = t[None]
    if t.ndim != 4 or t.shape[-1] != 3:
        raise ValueError(f"expected (B, H, W, 3) frames, got shape {tuple(t.shape)}")
    return t.permute(0, 3, 1, 2).contiguous()


class ImageEncoder(nn.Module):
    """Base class: subclasses set `feature_dim`, `image_size` and implement `encode`.

    `forward` does the input handling (dtype, resize, ImageNet normalisation) once for all encoders,
    so callers (policy, reward, figures) never need to know which encoder they hold.
    """

    feature_dim: int
    image_size: int

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 [0,255] or float [0,1] (B,3,H,W) -> normalised float (B,3,S,S) with S = image_size."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"expected (B, 3, H, W) images, got shape {tuple(images.shape)}")
        x = images.to(self._mean.device)
        x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
        if x.shape[-2:] != (self.image_size, self.image_size):
            x = F.interpolate(
                x,
                size=(self.image_size, self.image_size),
                mode="bilinear",
                antialias=True,
                align_corners=False,
            )
        return (x - self._mean) / self._std

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Features of already preprocessed images."""
        raise NotImplementedError

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.preprocess(images)
        if self.training or torch.is_grad_enabled():
            return self.encode(x)
        return self._inference_encode(x)

    def _inference_encode(self, x: torch.Tensor) -> torch.Tensor:
        """`encode` of a frozen encoder (eval mode, no grad: the policy loop's and the reward's frames),
        through a copy with each BatchNorm folded into its conv and channels-last memory: the same
        features to float rounding (tests/test_encoder_inference.py), and faster: its effect on the policy
        loop is in benchmarks/results/policy_speed.txt.
        The copy is rebuilt whenever a weight or buffer changes (loaded, trained); an encode that
        torch.fx cannot trace runs unfused."""
        key = tuple((t.data_ptr(), t._version, t.device, t.dtype) for t in (*self.parameters(), *self.buffers()))
        cache = self.__dict__.get("_inference_cache")
        if cache is None or cache[0] != key:
            self.__dict__.pop("_inference_cache", None)  # not into the copy that replaces it
            cache = (key, _fused_encode(self))
            self.__dict__["_inference_cache"] = cache  # not a submodule: never saved, moved or trained
        if cache[1] is None:
            return self.encode(x)
        return cache[1](x.contiguous(memory_format=torch.channels_last))

    def gradcam_layer(self) -> nn.Module:
        """The spatial feature map Grad-CAM visualises (the last conv stage)."""
        raise NotImplementedError


class _Encode(nn.Module):
    """`encoder.encode` as a module's forward, so torch.fx can trace it."""

    def __init__(self, encoder: ImageEncoder):
        super().__init__()
        self.encoder = encoder

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder.encode(x)


def _fused_encode(encoder: ImageEncoder) -> nn.Module | None:
    """An eval-mode copy of `encoder.encode` with conv + BatchNorm folded, channels-last; None if untraceable."""
    with warnings.catch_warnings():  # the module imports torch.jit's deprecated script_method on load
        warnings.simplefilter("ignore", DeprecationWarning)
        from torch.fx.experimental.optimization import fuse as fuse_conv_bn
    try:
        fused = fuse_conv_bn(_Encode(encoder).eval())  # traces and folds a deep copy; `encoder` is untouched
    except (torch.fx.proxy.TraceError, TypeError, NotImplementedError) as error:
        logger.debug("%s: unfused inference (%s)", type(encoder).__name__, error)
        return None
    return fused.to(memory_format=torch.channels_last).requires_grad_(False)
