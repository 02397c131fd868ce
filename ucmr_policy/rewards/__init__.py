"""Reward models that score the robot against human demonstrations from what it sees and hears."""

from ucmr_policy.rewards.multimodal import (
    DemoBank,
    MultimodalReward,
    MultimodalRewardConfig,
    RewardError,
    step_formants,
)

__all__ = ["DemoBank", "MultimodalReward", "MultimodalRewardConfig", "RewardError", "step_formants"]
