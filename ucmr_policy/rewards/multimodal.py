"""The multimodal imitation reward (paper Eq. 4), against the successful human demonstrations.

    r_k = gamma_audio * cos(formants of the robot's step k, formants of the demo at step k)
        + gamma_image * cos(UCMR(robot image after step k), UCMR(demo image at step k))

Protocol. A `DemoBank` holds, per successful demonstration, the encoder features of every frame and
the formant vector of every 50 ms window (what a dataset stores). `MultimodalReward(bank, config)`
precomputes one target per robot macro step k = 1..K and demo:
  * alignment "progress" (default): robot step k of K is compared with the demo at fraction k/K of
    its length, so a demo that pours in 7 s and one that pours in 9 s both end where the robot's
    10-step episode ends; "time": the demo at k * macro_duration_s (clipped to its last frame).
  * image target: the demo frame at that point; audio target: the mean of the standardised formant
    vectors of the demo windows between the points of steps k-1 and k (standardised with the mean
    and std of all demo windows, so Hz-sized formants do not swamp energy and bandwidths in the
    cosine). The robot side is the mean of the standardised formants of its step's audio windows.
  * `window` (in robot steps, default 0): the image target of step k is the best-matching demo frame
    within +-window steps of k's point, so a robot that is a little behind or ahead of a demo's
    timing (its tilt is limited to one macro step per second, a person's is not) is not punished
    for it; the audio target stays the step's own window mean.
  * `center_image` (default off): both sides' features have the mean demo feature subtracted before
    the cosine, so the similarity measures what differs between moments of a pour rather than
    what every frame of the scene shares (raw post-ReLU features all have cosines near 1).
  * several demos are combined per step by "max" (the nearest demo, default: a robot that follows
    any one demo is rewarded fully) or "mean".
Variants "image" and "audio" keep one term (the single-modality ablation of Table III).

`audio_term` picks the audio term: "formants" (default: Eq. 4's cosine above, what the paper-faithful
rows use) or "listening" (`ucmr_policy.rewards.listening`: how full the robot's cup sounds against how
full the demos' cups sounded at the aligned moment, less a penalty where pour-out is heard; the
robot's side comes in as a `StepHearing`, the demos' from their per-window resonance and cups).
The reward reads only what a robot perceives (its camera frame and microphone); never the simulator's truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from ucmr_policy.audio.formants import FORMANT_FEATURE_NAMES, formant_features_batch
from ucmr_policy.audio.listener import ListenerConfig
from ucmr_policy.constants import EPISODE_MACRO_STEPS, FPS, MACRO_DURATION_S, window_samples
from ucmr_policy.rewards.listening import CupGeometry, StepHearing, fill_fractions

REWARD_VARIANTS = ("multimodal", "image", "audio")
ALIGNMENTS = ("progress", "time")
COMBINES = ("max", "mean")
AUDIO_TERMS = ("formants", "listening")
LISTENING_TARGETS = ("aligned", "final")
LISTENING_SCALES = ("cup", "demo_fill")
MIN_DEMO_FILL_SCALE = 0.05  # demo_fill: a demo heard to pour under 5 % of its cup (10 ml of 200) is scaled as 5 %
MAX_RELATIVE_FILL_ERROR = 2.0  # demo_fill: the error counts up to twice the demo's pour (a floor of -1 on the term)


@dataclass
class MultimodalRewardConfig:
    variant: str = "multimodal"  # "image" / "audio": single-modality ablation (Table III)
    gamma_audio: float = 0.5  # gamma_1 of Eq. 4 (the paper gives no value)
    gamma_image: float = 0.5  # gamma_2 of Eq. 4
    alignment: str = "progress"
    combine: str = "max"
    window: float = 0.0  # +- robot steps around each step's demo point searched for the image target
    center_image: bool = False  # subtract the mean demo feature before the image cosine
    audio_term: str = "formants"  # "listening": the listener's fill against the demos' (module docstring)
    listening_target: str = "aligned"  # listening: the demo's fill at the aligned moment, or "final": at its end
    pour_out_penalty: float = 1.0  # listening: subtracted per share of the step's windows where pour-out is heard
    listening_scale: str = "cup"  # listening: the fill error as a fraction of the cup, or "demo_fill": of the pour
    episode_steps: int = EPISODE_MACRO_STEPS
    macro_duration_s: float = MACRO_DURATION_S

    def problems(self) -> list[str]:
        out = []
        for name, allowed in (
            ("variant", REWARD_VARIANTS),
            ("alignment", ALIGNMENTS),
            ("combine", COMBINES),
            ("audio_term", AUDIO_TERMS),
            ("listening_target", LISTENING_TARGETS),
            ("listening_scale", LISTENING_SCALES),
        ):
            if getattr(self, name) not in allowed:
                out.append(f"reward.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        for name in ("gamma_audio", "gamma_image", "pour_out_penalty"):
            if getattr(self, name) < 0:
                out.append(f"reward.{name} must be >= 0, got {getattr(self, name)}")
        if self.window < 0:
            out.append(f"reward.window must be >= 0, got {self.window}")
        if self.episode_steps < 1:
            out.append(f"reward.episode_steps must be >= 1, got {self.episode_steps}")
        if not self.macro_duration_s > 0:
            out.append(f"reward.macro_duration_s must be > 0, got {self.macro_duration_s}")
        return out

    @property
    def weights(self) -> tuple[float, float]:
        """(audio, image) weights after the variant switch."""
        if self.variant == "image":
            return 0.0, self.gamma_image
        if self.variant == "audio":
            return self.gamma_audio, 0.0
        return self.gamma_audio, self.gamma_image


class RewardError(ValueError):
    """Demonstrations or robot observations the reward cannot use; the message names the problem."""


@dataclass
class DemoBank:
    """Per successful demo: frame features (T_i, D) and window formants (T_i, F), frame-aligned; for the
    listening term also the listener's resonance per window (T_i,) (0: none heard) and the demo's cup."""

    image_features: list[np.ndarray]
    formants: list[np.ndarray]
    resonance_hz: list[np.ndarray] | None = None
    cups: list[CupGeometry] | None = None

    def __post_init__(self) -> None:
        problems = []
        if not self.image_features:
            problems.append("no successful demonstration: the reward needs at least one")
        if len(self.image_features) != len(self.formants):
            problems.append(f"{len(self.image_features)} feature sequences but {len(self.formants)} formant ones")
        for i, (f, a) in enumerate(zip(self.image_features, self.formants, strict=False)):
            if f.ndim != 2 or a.ndim != 2 or len(f) != len(a) or len(f) < 2:
                problems.append(f"demo {i}: features {f.shape} and formants {a.shape} must be (T, D), (T, F), T >= 2")
            elif a.shape[1] != len(FORMANT_FEATURE_NAMES):
                problems.append(f"demo {i}: {a.shape[1]} formant features, expected {len(FORMANT_FEATURE_NAMES)}")
        if (self.resonance_hz is None) != (self.cups is None):
            problems.append("the demos' resonance and their cups come together (the listening term needs both)")
        elif self.resonance_hz is not None:
            if not len(self.resonance_hz) == len(self.cups) == len(self.image_features):
                problems.append(
                    f"{len(self.image_features)} demos but {len(self.resonance_hz)} resonance tracks "
                    f"and {len(self.cups)} cups"
                )
            for i, (f, hz) in enumerate(zip(self.image_features, self.resonance_hz, strict=False)):
                if np.asarray(hz).reshape(-1).shape != (len(f),):
                    problems.append(f"demo {i}: resonance {np.asarray(hz).shape} must hold one value per frame")
        if problems:
            raise RewardError("; ".join(problems))

    @property
    def feature_dim(self) -> int:
        return int(self.image_features[0].shape[1])

    def formant_stats(self) -> tuple[np.ndarray, np.ndarray]:
        allf = np.concatenate(self.formants).astype(np.float64)
        return allf.mean(0), np.maximum(allf.std(0), 1e-6)

    def fill_fractions(self, config: ListenerConfig | None = None) -> list[np.ndarray]:
        """Per demo, (T_i,) the fill its cup sounds to hold at each frame, as a fraction of that cup."""
        if self.resonance_hz is None:
            raise RewardError("the listening audio term needs the demos' resonance (observation.resonance_hz)")
        return [fill_fractions(hz, cup, config) for hz, cup in zip(self.resonance_hz, self.cups, strict=True)]


WINDOW_SAMPLES_PER_STEP = 4  # image targets searched per robot step of window (a rectangular tensor)


def _step_points(length: int, cfg: MultimodalRewardConfig, shift: float = 0.0) -> np.ndarray:
    """Demo frame index at the end of each robot step 0..K (index 0 = the start), `shift` steps later."""
    k = np.arange(cfg.episode_steps + 1) + shift
    if cfg.alignment == "progress":
        points = np.round(k / cfg.episode_steps * (length - 1))
    else:
        points = np.round(k * cfg.macro_duration_s * FPS)
    return np.clip(points, 0, length - 1).astype(int)


def _window_shifts(cfg: MultimodalRewardConfig) -> np.ndarray:
    n = int(np.ceil(cfg.window * WINDOW_SAMPLES_PER_STEP))
    return np.linspace(-cfg.window, cfg.window, 2 * n + 1)


def _window_means(z: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Mean of rows (a, b] for consecutive points a, b; the row at b when a demo is shorter than K steps."""
    pairs = zip(points[:-1], points[1:], strict=True)
    return np.stack([z[a + 1 : b + 1].mean(0) if b > a else z[b] for a, b in pairs])


class MultimodalReward:
    """Eq. 4 against a `DemoBank`; call with robot features, step formants and the step number."""

    def __init__(self, bank: DemoBank, cfg: MultimodalRewardConfig | None = None):
        self.cfg = cfg = cfg or MultimodalRewardConfig()
        problems = cfg.problems()
        if problems:
            raise RewardError("; ".join(problems))
        self.mean, self.std = bank.formant_stats()
        all_features = np.concatenate(bank.image_features)
        center = all_features.mean(0) if cfg.center_image else np.zeros(all_features.shape[1])
        image_targets, audio_targets = [], []
        for feats, formants in zip(bank.image_features, bank.formants, strict=True):
            pts = _step_points(len(feats), cfg)
            z = (formants - self.mean) / self.std
            shifted = [feats[_step_points(len(feats), cfg, s)[1:]] for s in _window_shifts(cfg)]
            image_targets.append(np.stack(shifted, 1) - center)  # (K, S, D)
            audio_targets.append(_window_means(z, pts))
        # (K, M, S, D) and (K, M, F): step-major so a batch of step numbers indexes them directly.
        self.image_targets = torch.as_tensor(np.stack(image_targets, 1), dtype=torch.float32)
        self.image_center = torch.as_tensor(center, dtype=torch.float32)
        self.audio_targets = torch.as_tensor(np.stack(audio_targets, 1), dtype=torch.float32)
        self.feature_dim = bank.feature_dim
        self.fill_targets = None  # (K, M): listening term, each demo's fill fraction robot step k is compared with
        if cfg.audio_term == "listening":
            fills = bank.fill_fractions()
            if cfg.listening_target == "final":
                per_demo = [np.full(cfg.episode_steps, f[-1]) for f in fills]
            else:
                per_demo = [f[_step_points(len(f), cfg)[1:]] for f in fills]
            self.fill_targets = torch.as_tensor(np.stack(per_demo, 1), dtype=torch.float32)
            by_pour = cfg.listening_scale == "demo_fill"
            scale = [max(float(f[-1]), MIN_DEMO_FILL_SCALE) if by_pour else 1.0 for f in fills]
            self.fill_scale = torch.as_tensor(scale, dtype=torch.float32)  # (M,)

    @property
    def num_demos(self) -> int:
        return int(self.image_targets.shape[1])

    def standardise(self, formants: np.ndarray) -> np.ndarray:
        return (np.asarray(formants, np.float64) - self.mean) / self.std

    def __call__(
        self,
        image_features: torch.Tensor,
        step_formants: np.ndarray | None,
        step: np.ndarray,
        heard: StepHearing | None = None,
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Rewards (B,) for robot features (B, D), formants of each step's windows (B, W, F) (the formant
        term) or what the robot heard in each step (`heard`, the listening term), steps in 1..K."""
        step = np.asarray(step, dtype=int)
        if image_features.ndim != 2 or image_features.shape[1] != self.feature_dim:
            raise RewardError(f"robot features must be (B, {self.feature_dim}), got {tuple(image_features.shape)}")
        if step.min() < 1 or step.max() > self.cfg.episode_steps:
            raise RewardError(f"step numbers must be in 1..{self.cfg.episode_steps}, got {step.tolist()}")
        k = torch.as_tensor(step - 1)
        robot_image = (image_features.float() - self.image_center)[:, None, None, :]
        image_sim = F.cosine_similarity(robot_image, self.image_targets[k], dim=-1).max(-1).values  # (B, M)
        extra = {}
        if self.fill_targets is not None:
            if heard is None or len(heard) != len(step):
                raise RewardError(f"the listening audio term needs what the robot heard in each of {len(step)} steps")
            fill = torch.as_tensor(heard.fill_fraction, dtype=torch.float32)
            pour_out = torch.as_tensor(heard.pour_out_share, dtype=torch.float32)
            penalty = self.cfg.pour_out_penalty * pour_out[:, None]
            error = ((fill[:, None] - self.fill_targets[k]).abs() / self.fill_scale).clamp(max=MAX_RELATIVE_FILL_ERROR)
            audio_sim = 1.0 - error - penalty  # (B, M)
            extra = {"heard_fill": fill, "pour_out_share": pour_out}
        else:
            robot_audio = torch.as_tensor(self.standardise(step_formants).mean(1), dtype=torch.float32)  # (B, F)
            audio_sim = F.cosine_similarity(robot_audio[:, None, :], self.audio_targets[k], dim=-1)
        w_audio, w_image = self.cfg.weights
        total = w_audio * audio_sim + w_image * image_sim  # (B, M)
        reward = total.max(1).values if self.cfg.combine == "max" else total.mean(1)
        best = total.argmax(1)
        rows = torch.arange(len(best))
        return reward, {"audio_sim": audio_sim[rows, best], "image_sim": image_sim[rows, best], **extra}


def step_formants(audio_chunks: np.ndarray, sample_rate: int) -> np.ndarray:
    """(B, S) audio of one macro step each -> (B, W, F) formants of its W consecutive 50 ms windows."""
    audio_chunks = np.asarray(audio_chunks, np.float32)
    n = window_samples(sample_rate)
    if audio_chunks.ndim != 2 or audio_chunks.shape[1] < n or audio_chunks.shape[1] % n:
        raise RewardError(f"audio chunks must be (B, W * {n}) samples at {sample_rate} Hz, got {audio_chunks.shape}")
    b, s = audio_chunks.shape
    windows = audio_chunks.reshape(b * (s // n), n)
    return formant_features_batch(windows, sample_rate).reshape(b, s // n, -1)
