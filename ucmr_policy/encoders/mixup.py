"""Task-Performer Mixup (paper §3.2): every training image ends up showing both performers.

A human task image is mixed with a random auxiliary image of the robot waving empty-handed, a robot
task image with one of the human, so "who performs" no longer tells the classes apart and the
encoder has to look at the task (kettle, stream, cup). The label stays the task image's label.

Two operators (`MixupConfig.mode`):
  * "blend" (default): out = lam * task + (1 - lam) * aux, lam ~ U[0.5, 0.7] per image. Every pixel
    of both images contributes, the task image always dominates, and nothing scene-specific is
    assumed.
  * "composite": only the aux pixels that differ from the aux pool's background (per-pixel median of
    that performer's pool, i.e. the empty scene) are laid over the task image with weight 1 - lam.
    The task keeps full contrast outside the other performer's silhouette; use it when the aux
    images are shot from the task camera with a static scene.
  * "none": the raw task images, unmixed: for a baseline encoder trained on the same frames without
    the mixup (the offline stand-in for a generic pretrained network).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ucmr_policy.constants import HUMAN, PERFORMER_NAMES, ROBOT

MIXUP_MODES = ("blend", "composite", "none")


@dataclass
class MixupConfig:
    mode: str = "blend"  # "blend" | "composite" | "none"
    task_weight_min: float = 0.5  # lam range for the task image; the brief's [0.5, 0.7]
    task_weight_max: float = 0.7
    composite_threshold: float = 0.08  # |aux - background| (in [0, 1]) above which a pixel is "performer"

    def __post_init__(self):
        if self.mode not in MIXUP_MODES:
            raise ValueError(f"mixup.mode must be one of {MIXUP_MODES}, got {self.mode!r}")
        if not 0.5 <= self.task_weight_min <= self.task_weight_max <= 1.0:
            raise ValueError("need 0.5 <= mixup.task_weight_min <= mixup.task_weight_max <= 1")


class TaskPerformerMixup:
    """Holds the auxiliary pools (uint8 (M, 3, H, W) + performer tags) and mixes batches on their device."""

    def __init__(self, aux_images: torch.Tensor, aux_performer: torch.Tensor, cfg: MixupConfig | None = None):
        self.cfg = cfg or MixupConfig()
        aux_performer = torch.as_tensor(aux_performer, device=aux_images.device)
        self.pools = {p: aux_images[aux_performer == p] for p in (HUMAN, ROBOT)}
        self.backgrounds = {}
        if self.cfg.mode == "composite":
            for p, pool in self.pools.items():
                if len(pool):
                    self.backgrounds[p] = pool.float().median(dim=0).values / 255.0

    def to(self, device: torch.device | str) -> TaskPerformerMixup:
        self.pools = {p: v.to(device) for p, v in self.pools.items()}
        self.backgrounds = {p: v.to(device) for p, v in self.backgrounds.items()}
        return self

    def check_pools(self, performers: torch.Tensor) -> None:
        """Raise if a performer present in `performers` has no partner pool to mix with."""
        if self.cfg.mode == "none":
            return
        for p in torch.unique(torch.as_tensor(performers)).tolist():
            if p not in PERFORMER_NAMES:
                raise ValueError(f"performer tag {p} is not one of {PERFORMER_NAMES}")
            other = 1 - p
            if len(self.pools[other]) == 0:
                need, have = PERFORMER_NAMES[other], PERFORMER_NAMES[p]
                raise ValueError(
                    f"Task-Performer Mixup needs auxiliary {need} images to mix with the {have} training "
                    f"images, but the {need} aux pool is empty"
                )

    def __call__(
        self, images: torch.Tensor, performer: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """uint8 (B,3,H,W) task images + (B,) performer tags -> mixed float images in [0, 1].

        The pools must be on the images' device (see `to`); `generator` makes the draw reproducible.
        """
        if self.cfg.mode == "none":
            return images.float() / 255.0
        self.check_pools(performer)
        device = images.device
        performer = performer.to(device)
        task = images.float() / 255.0
        aux = torch.empty_like(task)
        mask = torch.ones_like(task[:, :1]) if self.cfg.mode == "composite" else None
        for p in (HUMAN, ROBOT):
            rows = (performer == p).nonzero(as_tuple=True)[0]
            if len(rows) == 0:
                continue
            pool = self.pools[1 - p]
            pick = torch.randint(len(pool), (len(rows),), device=device, generator=generator)
            partner = pool[pick].float() / 255.0
            aux[rows] = partner
            if mask is not None:
                diff = (partner - self.backgrounds[1 - p]).abs().amax(dim=1, keepdim=True)
                mask[rows] = (diff > self.cfg.composite_threshold).float()
        lo, hi = self.cfg.task_weight_min, self.cfg.task_weight_max
        lam = lo + (hi - lo) * torch.rand(len(task), 1, 1, 1, device=device, generator=generator)
        if mask is None:
            return lam * task + (1 - lam) * aux
        return task + (1 - lam) * mask * (aux - task)
