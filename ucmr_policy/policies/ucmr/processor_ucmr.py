"""Pre/post-processing of the UCMR policy: LeRobot's default scaffold with identity normalisation.

Images reach the policy as LeRobot's env preprocessing leaves them ((B, 3, H, W) float in [0, 1]);
the encoder resizes and ImageNet-normalises them itself, and actions are one-hot, so nothing is
normalised here.
"""

from __future__ import annotations

from lerobot.processor import make_default_pre_post_processors


def make_ucmr_pre_post_processors(config, dataset_stats=None):
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
