"""The UCMR model (paper §3.2, Fig. 2): encoding module + SimSiam heads + 3-class classification module.

    images -> backbone -> pooled -> Linear -> 512-d representation  (what the policy and reward use)
                                             |-> projector -> predictor   (ConLoss, Eq. 2)
                                             |-> classifier (3 logits)    (CroMLoss, Eq. 3)

`save_pretrained(dir)` writes model.safetensors + config.json; `from_pretrained(dir_or_repo_id)`
reads them back (safetensors only, strict key matching; no pickle). config.json holds the config's
fields only, no class name, so a saved directory loads whatever the classes are called.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from huggingface_hub import PyTorchModelHubMixin
from torch import nn

from ucmr_policy.constants import ENCODER_FEATURE_DIM, NUM_CLASSES
from ucmr_policy.encoders.backbones import build_trunk
from ucmr_policy.encoders.base import ImageEncoder
from ucmr_policy.encoders.pretrained import load_pretrained, saved_or_new
from ucmr_policy.encoders.simsiam import SimSiamHead


@dataclass
class UCMREncoderConfig:
    backbone: str = "resnet50"  # paper §4.1.1
    image_size: int = 244  # paper §4.1.1: "input images are resized to 244 x 244"
    feature_dim: int = ENCODER_FEATURE_DIM  # paper §4.1.2: the policy takes the 512-d UCMR feature
    proj_dim: int = 2048  # SimSiam builder default (dim)
    pred_dim: int = 512  # SimSiam builder default (pred_dim)
    num_classes: int = NUM_CLASSES  # noise / pour in / pour out (§3.1)
    pretrained_path: str | None = None  # optional local ImageNet weights for the backbone at init


class UCMREncoder(ImageEncoder, PyTorchModelHubMixin, library_name="ucmr_policy", tags=["ucmr", "image-encoder"]):
    def __init__(self, config: UCMREncoderConfig | None = None):
        super().__init__()
        self.config = config = config or UCMREncoderConfig()
        self._hub_mixin_config = config  # so save_pretrained writes config.json even for UCMREncoder()
        trunk = build_trunk(config.backbone, config.pretrained_path)
        self.backbone, self._cam_name = trunk.net, trunk.cam_layer
        self.head = (
            nn.Identity() if trunk.pool_dim == config.feature_dim else nn.Linear(trunk.pool_dim, config.feature_dim)
        )
        self.simsiam_head = SimSiamHead(config.feature_dim, config.proj_dim, config.pred_dim)
        self.classifier = nn.Linear(config.feature_dim, config.num_classes)
        self.feature_dim, self.image_size = config.feature_dim, config.image_size

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.backbone(x))

    def logits(self, images: torch.Tensor) -> torch.Tensor:
        """Proxy-task logits (noise / pour in / pour out) of raw or augmented images."""
        return self.classifier(self(images))

    def simsiam_outputs(self, view1: torch.Tensor, view2: torch.Tensor):
        """(p1, p2, z1, z2) of two views, z detached; feed to `simsiam_loss`."""
        return self.simsiam_head(self(view1), self(view2))

    def gradcam_layer(self) -> nn.Module:
        return self.backbone.get_submodule(self._cam_name)

    @classmethod
    def _from_pretrained(cls, *, model_id: str, map_location: str = "cpu", strict: bool = True, config=None, **kwargs):
        return load_pretrained(cls, UCMREncoderConfig, model_id, config, map_location, strict, **kwargs)


def make_ucmr_encoder(path: str | None = None, **config_kwargs) -> UCMREncoder:
    """A trained UCMR from a local dir / Hub repo id (`path`), or a fresh one from UCMREncoderConfig fields."""
    return saved_or_new(
        UCMREncoder.from_pretrained, lambda **kw: UCMREncoder(UCMREncoderConfig(**kw)), path, config_kwargs
    )
