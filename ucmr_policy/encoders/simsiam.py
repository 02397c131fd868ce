"""SimSiam pieces (Chen & He 2021), the paper's ConLoss (Eq. 2).

Written after facebookresearch/simsiam's builder.py: a 3-layer projector ending in affine-free BN, a
2-layer bottleneck predictor, and the stop-gradient on the projector output (the target branch).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def projector(in_dim: int, dim: int) -> nn.Sequential:
    """Linear-BN-ReLU x2, Linear, BN(affine=False): the output BN is what keeps SimSiam from collapsing."""
    return nn.Sequential(
        nn.Linear(in_dim, dim, bias=False),
        nn.BatchNorm1d(dim),
        nn.ReLU(inplace=True),
        nn.Linear(dim, dim, bias=False),
        nn.BatchNorm1d(dim),
        nn.ReLU(inplace=True),
        nn.Linear(dim, dim, bias=False),
        nn.BatchNorm1d(dim, affine=False),
    )


def predictor(dim: int, pred_dim: int) -> nn.Sequential:
    """Bottleneck MLP dim -> pred_dim -> dim (the paper's F), no BN on the output."""
    return nn.Sequential(
        nn.Linear(dim, pred_dim, bias=False),
        nn.BatchNorm1d(pred_dim),
        nn.ReLU(inplace=True),
        nn.Linear(pred_dim, dim),
    )


class SimSiamHead(nn.Module):
    """Projector + predictor on top of an encoder's features; returns (p1, p2, z1.detach(), z2.detach())."""

    def __init__(self, in_dim: int, dim: int = 2048, pred_dim: int = 512):
        super().__init__()
        self.projector = projector(in_dim, dim)
        self.predictor = predictor(dim, pred_dim)

    def forward(self, f1: torch.Tensor, f2: torch.Tensor):
        z1, z2 = self.projector(f1), self.projector(f2)
        p1, p2 = self.predictor(z1), self.predictor(z2)
        return p1, p2, z1.detach(), z2.detach()  # detach = stop-gradient on the target branch


def simsiam_loss(p1: torch.Tensor, p2: torch.Tensor, z1: torch.Tensor, z2: torch.Tensor) -> torch.Tensor:
    """Symmetric negative cosine similarity, -(D(p1, sg(z2)) + D(p2, sg(z1))) / 2; minimum -1.

    The targets are detached here as well, so the stop-gradient holds whatever the caller passes.
    """
    return -0.5 * (
        F.cosine_similarity(p1, z2.detach(), dim=1).mean() + F.cosine_similarity(p2, z1.detach(), dim=1).mean()
    )
