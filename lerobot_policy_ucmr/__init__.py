"""LeRobot plugin entry: importing this registers the `ucmr` and `ucmr_metaworld` env types and the `ucmr` and
`fewshot_bc` policy types.

LeRobot's `register_third_party_plugins()` imports every installed distribution whose name starts
with `lerobot_policy_`; the real code lives in `ucmr_policy` (the second paper's types in `ucmr_policy.fewshot`).
This module only registers.
"""

import ucmr_policy  # noqa: F401  (registers the gymnasium ids)
from ucmr_policy.envs.lerobot_config import UCMRPourEnvConfig  # noqa: F401
from ucmr_policy.fewshot.lerobot_config import MetaWorldFewShotEnvConfig  # noqa: F401
from ucmr_policy.fewshot.policies.fewshot_bc import (  # noqa: F401
    FewShotBCConfig,
    FewShotBCPolicy,
    make_fewshot_bc_pre_post_processors,
)
from ucmr_policy.policies.ucmr import UCMRConfig, UCMRPolicy, make_ucmr_pre_post_processors  # noqa: F401
