"""Pre/post-processing of the few-shot BC policy: LeRobot's default scaffold with identity normalisation.

Images reach the policy as LeRobot leaves them ((B, [T,] 3, H, W) float in [0, 1]); the
representation resizes and normalises them itself, the head's BatchNorm standardises its input, and
the demonstrators' actions already lie in [-1, 1].
"""

from __future__ import annotations

from lerobot.processor import make_default_pre_post_processors


def make_fewshot_bc_pre_post_processors(config, dataset_stats=None):
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
