"""The listening audio term: how full the robot's cup sounds against how full the demos' cups sounded.

The alternative to Eq. 4's formant cosine (`MultimodalRewardConfig.audio_term = "listening"`). Both
sides are heard, never measured: the listener (`ucmr_policy.audio.listener`) tracks the air-column
resonance of every 50 ms window, and `fill_estimate` turns it into millilitres given the container,
which the robot knows (its own cup, named by the task, as in *The Sound of Water*) and a dataset
records per demo. Fills are compared as fractions of each cup's capacity, so a demo poured into one
cup teaches a robot pouring into another.

    listening_k = 1 - |fill_robot_k - fill_demo_k| - pour_out_penalty * (share of step k's windows
                  where pour-out is heard: loud water sound with no cavity resonance)

`fill_demo_k` is the demo's fill at the moment robot step k is aligned with ("aligned", the same
alignment as the image target) or at the demo's end ("final": the fill the pour is heading for).

`EpisodeHearing` keeps one causal listener state per env across an episode's steps (the listener
needs the windows before a step to hear it: its context median and ridge path run over them), all
envs heard in one pass; one is made per rollout, whose envs each play one episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ucmr_policy.audio.listener import FillTracker, ListenerConfig, ResonanceListener, fill_estimate, pour_out_heard
from ucmr_policy.constants import window_samples
from ucmr_policy.envs.specs import resolve_cup
from ucmr_policy.physics import cylinder_capacity_ml


@dataclass(frozen=True)
class CupGeometry:
    """The container a recording was poured into: inner radius and height (m)."""

    radius_m: float
    height_m: float

    @property
    def capacity_ml(self) -> float:
        return cylinder_capacity_ml(self.radius_m, self.height_m)

    @classmethod
    def of(cls, cup: str) -> CupGeometry:
        """A named cup's geometry (`envs.specs.CUPS`): what the robot knows of the cup its task names."""
        spec = resolve_cup(cup)
        return cls(spec.radius_m, spec.height_m)


def fill_fractions(resonance_hz: np.ndarray, cup: CupGeometry, config: ListenerConfig | None = None) -> np.ndarray:
    """(T,) per-window resonance of one recording -> (T,) the fill it sounds to hold, as a fraction of the cup."""
    estimate = fill_estimate(np.asarray(resonance_hz).reshape(-1), cup.radius_m, cup.height_m, config)
    return np.asarray(estimate.ml, np.float64) / cup.capacity_ml


@dataclass(frozen=True)
class StepHearing:
    """What the robot heard in each env's step: (B,) fill fraction at the step's end, (B,) pour-out share."""

    fill_fraction: np.ndarray
    pour_out_share: np.ndarray

    def __len__(self) -> int:
        return len(self.fill_fraction)


class EpisodeHearing:
    """One causal listener per env, from the start of its episode: `hear` each step's audio in order."""

    def __init__(self, num_envs: int, sample_rate: int, cup: CupGeometry, config: ListenerConfig | None = None):
        self.sample_rate, self.cup, self.config = int(sample_rate), cup, config or ListenerConfig()
        self.window = window_samples(self.sample_rate)
        self._listener = ResonanceListener(self.sample_rate, self.window, self.config, streams=num_envs)
        self._fills = [FillTracker(cup.radius_m, cup.height_m, self.config) for _ in range(num_envs)]

    def hear(self, audio_chunks: np.ndarray) -> StepHearing:
        """(B, W * window) audio of one step per env -> its `StepHearing`."""
        audio_chunks = np.asarray(audio_chunks, np.float64)
        b = len(self._fills)
        if audio_chunks.ndim != 2 or len(audio_chunks) != b or audio_chunks.shape[1] % self.window:
            raise ValueError(f"audio chunks must be ({b}, W * {self.window}) samples, got {audio_chunks.shape}")
        track = self._listener.listen_streams(audio_chunks.reshape(b, -1, self.window))
        fill = np.array([t.update(hz).ml[-1] for t, hz in zip(self._fills, track.resonance_hz, strict=True)])
        pour_out = pour_out_heard(track, self.config).mean(axis=1).astype(np.float64)
        return StepHearing(fill / self.cup.capacity_ml, pour_out)
