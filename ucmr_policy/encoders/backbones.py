"""Convolutional trunks shared by the encoders: torchvision ResNets and a small ResNet for CPU runs.

Every trunk maps normalised images (B, 3, H, W) to pooled features (B, C) and names the conv stage
Grad-CAM should look at. Nothing here downloads anything: ImageNet weights are loaded only from a
local file the caller names.
"""

from __future__ import annotations

import logging
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn
from torchvision.models import resnet18, resnet34, resnet50
from torchvision.models.resnet import BasicBlock

logger = logging.getLogger(__name__)
_LOADING_CHECKPOINT = False  # set while from_pretrained builds a model whose weights come next


@contextmanager
def weights_from_checkpoint():
    """Silence the random-init warning while a model is built only to receive checkpoint weights."""
    global _LOADING_CHECKPOINT
    before, _LOADING_CHECKPOINT = _LOADING_CHECKPOINT, True
    try:
        yield
    finally:
        _LOADING_CHECKPOINT = before


_TORCHVISION = {"resnet18": (resnet18, 512), "resnet34": (resnet34, 512), "resnet50": (resnet50, 2048)}


@dataclass
class Trunk:
    """A pooled-feature network plus what the encoders need to know about it."""

    net: nn.Module
    pool_dim: int
    cam_layer: str = "layer4"  # submodule of `net` with the last spatial feature map (Grad-CAM)


class _ResNetTrunk(nn.Module):
    """ResNet without its fc: conv stem, four stages, global average pool."""

    def __init__(self, stem: nn.Module, layers: list[nn.Module]):
        super().__init__()
        self.stem = stem
        self.layer1, self.layer2, self.layer3, self.layer4 = layers
        self.pool = nn.AdaptiveAvgPool2d(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.layer4(self.layer3(self.layer2(self.layer1(self.stem(x)))))
        return torch.flatten(self.pool(x), 1)


def _small_resnet(widths: tuple[int, ...] = (32, 64, 128, 256)) -> Trunk:
    """ResNet-10-style trunk (one BasicBlock per stage, narrow) so a CPU run fits in minutes.

    The stem is a 3x3 stride-1 conv + 2x2 max-pool instead of ResNet's 7x7/2 + 3x3/2, because the
    CPU preset feeds 64-px images and the usual 4x downsampling in the stem would leave 2x2 maps.
    """
    stem = nn.Sequential(
        nn.Conv2d(3, widths[0], 3, padding=1, bias=False),
        nn.BatchNorm2d(widths[0]),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(2),
    )
    layers, in_ch = [], widths[0]
    for i, w in enumerate(widths):
        stride = 1 if i == 0 else 2
        down = None
        if stride != 1 or in_ch != w:
            down = nn.Sequential(nn.Conv2d(in_ch, w, 1, stride, bias=False), nn.BatchNorm2d(w))
        layers.append(nn.Sequential(BasicBlock(in_ch, w, stride, down)))
        in_ch = w
    net = _ResNetTrunk(stem, layers)
    return Trunk(net, widths[-1])


def load_local_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """Read a state dict from a local .safetensors file, or a .pth/.pt file without unpickling code."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"pretrained weights file not found: {path}")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    return torch.load(path, map_location="cpu", weights_only=True)


def build_trunk(name: str, pretrained_path: str | None = None) -> Trunk:
    """Build a trunk by name: "resnet18" | "resnet34" | "resnet50" | "resnet_small".

    `pretrained_path` (torchvision ImageNet weights, e.g. resnet50-11ad3fa6.pth, or .safetensors) is
    optional; without it the trunk is randomly initialised and a warning says so.
    """
    if name == "resnet_small":
        if pretrained_path:
            raise ValueError("resnet_small has no ImageNet weights; leave pretrained_path empty")
        return _small_resnet()
    if name not in _TORCHVISION:
        raise ValueError(f"unknown backbone {name!r}; choose from {sorted([*_TORCHVISION, 'resnet_small'])}")
    factory, pool_dim = _TORCHVISION[name]
    model = factory(weights=None)
    if pretrained_path:
        state = load_local_state_dict(pretrained_path)
        missing, unexpected = model.load_state_dict(state, strict=False)
        missing = [k for k in missing if not k.startswith("fc.")]
        if missing:
            raise ValueError(f"{pretrained_path} does not fit {name}: missing {missing[:5]}...")
        logger.info("loaded %s weights from %s (unused keys: %d)", name, pretrained_path, len(unexpected))
    elif not _LOADING_CHECKPOINT:
        logger.warning("%s: no local ImageNet weights given, using random initialisation", name)
    stem = nn.Sequential(model.conv1, model.bn1, model.relu, model.maxpool)
    net = _ResNetTrunk(stem, [model.layer1, model.layer2, model.layer3, model.layer4])
    return Trunk(net, pool_dim)
