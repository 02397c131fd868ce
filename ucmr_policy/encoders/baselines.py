"""Baseline encoders of the paper (§1, Fig. 1, Fig. 5, Table II): a ResNet50 and a ~3-layer CNN.

`ucmr_policy.encoders.factory` registers them as "resnet50" and "simple_cnn".
"""

from __future__ import annotations

import torch
from torch import nn

from ucmr_policy.constants import ENCODER_FEATURE_DIM
from ucmr_policy.encoders.backbones import build_trunk
from ucmr_policy.encoders.base import ImageEncoder


class ResNet50Encoder(ImageEncoder):
    """torchvision ResNet50 pooled features (2048-d).

    ImageNet weights come only from a local file (`pretrained_path`); without one the network is
    randomly initialised and a warning is logged, so nothing is ever downloaded.
    """

    def __init__(self, pretrained_path: str | None = None, image_size: int = 224):
        super().__init__()
        trunk = build_trunk("resnet50", pretrained_path)
        self.trunk, self._cam_name = trunk.net, trunk.cam_layer
        self.feature_dim, self.image_size = trunk.pool_dim, image_size
        self.pretrained = bool(pretrained_path)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.trunk(x)

    def gradcam_layer(self) -> nn.Module:
        return self.trunk.get_submodule(self._cam_name)


class SimpleCNNEncoder(ImageEncoder):
    """The "about three-layer CNN" the paper compares against (its refs [1, 3, 4]).

    Layers follow the Nature-DQN encoder that GAIfO-style IfO methods use: 8x8/4, 4x4/2, 3x3/1
    convs with 32, 64, 64 channels, then a linear layer to `feature_dim`.
    """

    def __init__(self, image_size: int = 84, feature_dim: int = ENCODER_FEATURE_DIM):
        super().__init__()
        self.image_size, self.feature_dim = image_size, feature_dim
        self.convs = nn.Sequential(
            nn.Conv2d(3, 32, 8, stride=4),
            nn.ReLU(),
            nn.Conv2d(32, 64, 4, stride=2),
            nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=1),
            nn.ReLU(),
        )
        with torch.no_grad():
            n_flat = self.convs(torch.zeros(1, 3, image_size, image_size)).numel()
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(n_flat, feature_dim), nn.ReLU())

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.convs(x))

    def gradcam_layer(self) -> nn.Module:
        return self.convs[-1]
