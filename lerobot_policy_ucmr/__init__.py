"""LeRobot plugin entry: importing this registers the `ucmr` env type (and, later, policies).

LeRobot's `register_third_party_plugins()` imports every installed distribution whose name
starts with `lerobot_policy_`; the real code lives in `ucmr_policy`.
"""

import ucmr_policy  # noqa: F401  (registers the gymnasium ids)
from ucmr_policy.envs.lerobot_config import UCMRPourEnvConfig  # noqa: F401
