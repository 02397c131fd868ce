"""Image encoders: one interface (`ImageEncoder`, `make_encoder`) for UCMR and the baselines.

from ucmr_policy.encoders import make_encoder
enc = make_encoder("ucmr", path="outputs/encoder_cpu/encoder")   # or a Hub repo id
feats = enc(images_uint8_bchw)                                    # (B, 512)

Layers: `base` (the interface) <- `ucmr`, `baselines` (the encoders) <- `factory` (by name) and
`train` (UCMR's two training stages on an `EncoderTrainingSet` from `data`). The second paper's
encoders (`ucmr_policy.fewshot`: `ec2`, `r3m`, `bcz`) register themselves with the factory when
imported; this package never imports them (the core sits below `fewshot`).
"""

from ucmr_policy.encoders.base import ImageEncoder, images_from_hwc
from ucmr_policy.encoders.data import EncoderTrainingSet
from ucmr_policy.encoders.factory import available_encoders, make_encoder, register_encoder
from ucmr_policy.encoders.mixup import MixupConfig, TaskPerformerMixup
from ucmr_policy.encoders.simsiam import SimSiamHead, simsiam_loss
from ucmr_policy.encoders.ucmr import UCMREncoder, UCMREncoderConfig

__all__ = [
    "EncoderTrainingSet",
    "ImageEncoder",
    "MixupConfig",
    "SimSiamHead",
    "TaskPerformerMixup",
    "UCMREncoder",
    "UCMREncoderConfig",
    "available_encoders",
    "images_from_hwc",
    "make_encoder",
    "register_encoder",
    "simsiam_loss",
]
