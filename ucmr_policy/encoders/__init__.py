"""Image encoders: one interface (`ImageEncoder`, `make_encoder`) for UCMR and the baselines.

from ucmr_policy.encoders import make_encoder
enc = make_encoder("ucmr", path="outputs/encoder_cpu/encoder")   # or a Hub repo id
feats = enc(images_uint8_bchw)                                    # (B, 512)
"""

from ucmr_policy.encoders.base import (
    ImageEncoder,
    available_encoders,
    images_from_hwc,
    make_encoder,
    register_encoder,
)
from ucmr_policy.encoders.data import EncoderTrainingSet
from ucmr_policy.encoders.mixup import HUMAN, ROBOT, MixupConfig, TaskPerformerMixup
from ucmr_policy.encoders.simsiam import SimSiamHead, simsiam_loss
from ucmr_policy.encoders.ucmr import UCMR, UCMRConfig

__all__ = [
    "HUMAN",
    "ROBOT",
    "UCMR",
    "EncoderTrainingSet",
    "ImageEncoder",
    "MixupConfig",
    "SimSiamHead",
    "TaskPerformerMixup",
    "UCMRConfig",
    "available_encoders",
    "images_from_hwc",
    "make_encoder",
    "register_encoder",
    "simsiam_loss",
]
