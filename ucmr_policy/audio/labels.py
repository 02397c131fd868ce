"""The three audio categories of the paper (§3.1): one definition for labeler, env and datasets."""

from __future__ import annotations

NOISE, POUR_IN, POUR_OUT = 0, 1, 2
LABEL_NAMES = ("noise", "pour_in", "pour_out")

# A window counts as pouring once this much liquid per second lands somewhere (ml/s).
FLOW_LABEL_THRESHOLD_ML_S = 0.5


def label_from_flows(flow_in_ml_s: float, flow_out_ml_s: float) -> int:
    """Ground-truth label of one audio window from where the stream landed during it."""
    if max(flow_in_ml_s, flow_out_ml_s) < FLOW_LABEL_THRESHOLD_ML_S:
        return NOISE
    return POUR_IN if flow_in_ml_s >= flow_out_ml_s else POUR_OUT
