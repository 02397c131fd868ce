"""Image encoders: one interface (`ImageEncoder`, `make_encoder`) for UCMR and the baselines.

from ucmr_policy.encoders import make_encoder
enc = make_encoder("ucmr", path="outputs/encoder_cpu/encoder")   # or a Hub repo id
feats = enc(images_uint8_bchw)                                    # (B, 512)

Layers: `base` (the interface) <- `ucmr`, `baselines` (the encoders) <- `factory` (by name) and
`train` (UCMR's two training stages on an `EncoderTrainingSet` from `data`). The EC² encoders
(`ec2`, `r3m`, `bcz`) register themselves with the factory; importing them here makes every name
available to `make_encoder` however the package is entered.
"""

from ucmr_policy.encoders import bcz, ec2, r3m  # noqa: F401  (they register "bcz", "ec2", "r3m")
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
