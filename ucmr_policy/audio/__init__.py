"""Audio of the pouring task, from the simulated flow to the labels the encoder learns from.

`synthesis` turns each control tick's flow into one window of sound, `formants` describes a window
by its resonances (the reward's audio features), `resonance` tracks a recording's cavity resonance
across windows in gain-free units, `labeler` names windows noise / pour-in / pour-out from those
tracks alone (no ground truth), `realism` puts a recording through what a phone adds (gain, room,
background, codec, clipping), and `labels` gives the simulator's ground truth of a window, used only
to evaluate the labeler. The three categories are contract constants (`ucmr_policy.constants`).
"""

from ucmr_policy.audio.formants import (
    FORMANT_FEATURE_NAMES,
    formant_feature_names,
    formant_features,
    formant_features_batch,
)
from ucmr_policy.audio.labels import label_from_flows
from ucmr_policy.audio.synthesis import AudioConfig, PouringSynth, TickAcoustics
from ucmr_policy.constants import LABEL_NAMES, NOISE, POUR_IN, POUR_OUT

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
