"""The UCMR policy (`--policy.type=ucmr`): frozen UCMR features -> PPO actor over the six macro actions."""

from ucmr_policy.policies.ucmr.configuration_ucmr import UCMRConfig
from ucmr_policy.policies.ucmr.modeling_ucmr import UCMRPolicy
from ucmr_policy.policies.ucmr.processor_ucmr import make_ucmr_pre_post_processors

__all__ = ["UCMRConfig", "UCMRPolicy", "make_ucmr_pre_post_processors"]
