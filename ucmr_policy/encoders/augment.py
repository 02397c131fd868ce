"""SimSiam view augmentations of the paper (§3.3): Resize, Cropping, Flipping, Rotation, Grayscale.

Each image in a batch draws its own crop / flip / rotation, and all three are folded into one affine
sampling grid, so one `grid_sample` call produces the whole batch at the model's input size on the
model's device. (torchvision.transforms.v2 on a batched tensor draws one set of parameters for the
whole batch; per-image parameters there would need a Python loop.) "Resize" is the resampling of
the crop to the model size, as in RandomResizedCrop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

_GRAY = (0.299, 0.587, 0.114)  # ITU-R 601 luma, as torchvision's rgb_to_grayscale


@dataclass
class AugmentConfig:
    crop_p: float = 0.8  # probability of a random resized crop (else the full frame)
    crop_scale_min: float = 0.4  # smallest crop area fraction; SimSiam uses 0.2, the task needs kettle + cup
    crop_ratio_max: float = 4 / 3  # aspect ratios in [1/r, r]
    flip_p: float = 0.5  # horizontal flip (the scene flips with the stream, so the label holds)
    rotation_p: float = 0.5
    rotation_degrees: float = 15.0  # +- range
    grayscale_p: float = 0.2  # SimSiam's RandomGrayscale(0.2)

    @classmethod
    def none(cls) -> AugmentConfig:
        return cls(crop_p=0.0, flip_p=0.0, rotation_p=0.0, grayscale_p=0.0)


def _rand(n: int, device, generator) -> torch.Tensor:
    return torch.rand(n, device=device, generator=generator)


def random_affine(n: int, cfg: AugmentConfig, aspect: float, device, generator=None) -> torch.Tensor:
    """(n, 2, 3) output->input affine matrices in grid_sample's normalised coordinates."""
    # crop window: half-extent (w, h) as fraction of the frame, centre anywhere that keeps it inside
    area = cfg.crop_scale_min + (1 - cfg.crop_scale_min) * _rand(n, device, generator)
    log_r = math.log(cfg.crop_ratio_max) * (2 * _rand(n, device, generator) - 1)
    w = torch.sqrt(area * torch.exp(log_r)).clamp(max=1.0)
    h = torch.sqrt(area / torch.exp(log_r)).clamp(max=1.0)
    use_crop = _rand(n, device, generator) < cfg.crop_p
    w, h = torch.where(use_crop, w, 1.0), torch.where(use_crop, h, 1.0)
    cx = (1 - w) * (2 * _rand(n, device, generator) - 1)
    cy = (1 - h) * (2 * _rand(n, device, generator) - 1)
    # rotation about the window centre, in pixel units (aspect = W / H) so it is a true rotation
    angle = math.radians(cfg.rotation_degrees) * (2 * _rand(n, device, generator) - 1)
    angle = torch.where(_rand(n, device, generator) < cfg.rotation_p, angle, 0.0)
    cos, sin = torch.cos(angle), torch.sin(angle)
    flip = torch.where(_rand(n, device, generator) < cfg.flip_p, -1.0, 1.0)
    theta = torch.zeros(n, 2, 3, device=device)
    theta[:, 0, 0] = w * cos * flip
    theta[:, 0, 1] = -w * sin / aspect
    theta[:, 1, 0] = h * sin * aspect * flip
    theta[:, 1, 1] = h * cos
    theta[:, 0, 2], theta[:, 1, 2] = cx, cy
    return theta


def augment_batch(
    images: torch.Tensor, cfg: AugmentConfig, out_size: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """float (B,3,H,W) in [0,1] -> one random view per image, (B,3,out_size,out_size) in [0,1]."""
    b, _, h, w = images.shape
    theta = random_affine(b, cfg, aspect=w / h, device=images.device, generator=generator)
    grid = F.affine_grid(theta, [b, 3, out_size, out_size], align_corners=False)
    out = F.grid_sample(images, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    if cfg.grayscale_p > 0:
        gray_w = torch.tensor(_GRAY, device=images.device).view(1, 3, 1, 1)
        gray = (out * gray_w).sum(dim=1, keepdim=True).expand_as(out)
        pick = (_rand(b, images.device, generator) < cfg.grayscale_p).view(b, 1, 1, 1)
        out = torch.where(pick, gray, out)
    return out
