"""Ground truth of the three audio categories (paper §3.1), from where the simulated stream landed.

The categories themselves (NOISE, POUR_IN, POUR_OUT, LABEL_NAMES) are contract constants, defined in
`ucmr_policy.constants` and re-exported here for the audio package's users.
"""

from __future__ import annotations

from ucmr_policy.constants import LABEL_NAMES, NOISE, POUR_IN, POUR_OUT

__all__ = ["FLOW_LABEL_THRESHOLD_ML_S", "LABEL_NAMES", "NOISE", "POUR_IN", "POUR_OUT", "label_from_flows"]

# A window counts as pouring once this much liquid per second lands somewhere (ml/s).
FLOW_LABEL_THRESHOLD_ML_S = 0.5


def label_from_flows(flow_in_ml_s: float, flow_out_ml_s: float) -> int:
    """Ground-truth label of one audio window from where the stream landed during it."""
    if max(flow_in_ml_s, flow_out_ml_s) < FLOW_LABEL_THRESHOLD_ML_S:
        return NOISE
    return POUR_IN if flow_in_ml_s >= flow_out_ml_s else POUR_OUT
