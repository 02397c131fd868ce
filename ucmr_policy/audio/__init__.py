"""Audio of the pouring task: labels, physics-driven synthesis, and formant features."""

from ucmr_policy.audio.formants import (
    FORMANT_FEATURE_NAMES,
    formant_feature_names,
    formant_features,
    formant_features_batch,
)
from ucmr_policy.audio.labels import LABEL_NAMES, NOISE, POUR_IN, POUR_OUT, label_from_flows
from ucmr_policy.audio.synthesis import AudioConfig, PouringSynth, TickAcoustics

__all__ = [
    "FORMANT_FEATURE_NAMES",
    "LABEL_NAMES",
    "NOISE",
    "POUR_IN",
    "POUR_OUT",
    "AudioConfig",
    "PouringSynth",
    "TickAcoustics",
    "formant_feature_names",
    "formant_features",
    "formant_features_batch",
    "label_from_flows",
]
