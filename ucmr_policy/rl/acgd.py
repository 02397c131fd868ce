"""ACGD's adaptive curriculum (Hermann et al., ICRA 2020): where along a demonstration episodes start.

Protocol. A difficulty d in [0, 1] sets where a *demo reset* starts: at fraction
f ~ U(mu - spread, mu + spread) of a demo's length, clipped to [0, 1], with mu = (1 - spread / 2) * (1 - d),
so d = 0 starts near the demo's end (almost poured: easy) and d = 1 at its beginning. With
probability p_regular = 0.5 * (success rate of regular episodes) + 0.5 * d an episode starts from the
env's normal start distribution instead, so the share of normal starts grows as the learner succeeds.
After every PPO update `update()` looks at the last `window` demo-reset episodes: a success rate above
`raise_above` raises d by `step`, below `lower_below` lowers it; d stays in [0, 1].

These are the mechanics of the authors' public code (step 0.002 per update, 20 episodes, 0.6 / 0.4,
std 10 of 150 steps), rescaled to 10-step episodes and a few hundred PPO updates: `step` 0.02
(about 50 successful updates from the end of the demos to their start) and `spread` 0.1 of a demo's
length. What counts as a success is the caller's: the fair default is a signal from the learner's
own reward, not the simulator's success flag (which our method never sees).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass
class CurriculumConfig:
    step: float = 0.02  # authors' code: 0.002 per update over far more updates
    spread: float = 0.1  # half-width of the start window, as a fraction of a demo's length
    window: int = 20  # episodes the success rate is taken over (authors' code)
    raise_above: float = 0.6
    lower_below: float = 0.4
    initial_difficulty: float = 0.0
    # What the learner counts as a success: its last step's image similarity to the demos (cosine of
    # encoder features, the reward's image term) at least this. Chosen on validation seeds.
    success_image_sim: float = 0.9

    def problems(self) -> list[str]:
        out = []
        if not 0 < self.step <= 1:
            out.append(f"curriculum.step must be in (0, 1], got {self.step}")
        if not 0 <= self.spread <= 1:
            out.append(f"curriculum.spread must be in [0, 1], got {self.spread}")
        if self.window < 1:
            out.append(f"curriculum.window must be >= 1, got {self.window}")
        if not 0 <= self.lower_below <= self.raise_above <= 1:
            out.append(
                f"need 0 <= curriculum.lower_below <= raise_above <= 1, got {self.lower_below}, {self.raise_above}"
            )
        if not 0 <= self.initial_difficulty <= 1:
            out.append(f"curriculum.initial_difficulty must be in [0, 1], got {self.initial_difficulty}")
        if not -1 <= self.success_image_sim <= 1:
            out.append(f"curriculum.success_image_sim must be a cosine in [-1, 1], got {self.success_image_sim}")
        return out


class Curriculum:
    """Difficulty, recent outcomes and start sampling; `state_dict` is plain JSON for checkpoints."""

    def __init__(self, cfg: CurriculumConfig | None = None):
        self.cfg = cfg = cfg or CurriculumConfig()
        problems = cfg.problems()
        if problems:
            raise ValueError("; ".join(problems))
        self.difficulty = cfg.initial_difficulty
        self.demo_outcomes: deque[bool] = deque(maxlen=cfg.window)
        self.regular_outcomes: deque[bool] = deque(maxlen=cfg.window)

    def p_regular(self) -> float:
        regular = float(np.mean(self.regular_outcomes)) if self.regular_outcomes else 0.0
        return 0.5 * regular + 0.5 * self.difficulty

    def sample_start(self, rng: np.random.Generator) -> float | None:
        """None for a normal start, else the fraction of a demo to start from."""
        if rng.random() < self.p_regular():
            return None
        spread = self.cfg.spread
        mu = (1.0 - spread / 2.0) * (1.0 - self.difficulty)
        return float(np.clip(rng.uniform(mu - spread, mu + spread), 0.0, 1.0))

    def record(self, from_demo: bool, success: bool) -> None:
        (self.demo_outcomes if from_demo else self.regular_outcomes).append(bool(success))

    def update(self) -> float:
        """After a PPO update: move d by one step if the recent demo-reset success rate says so."""
        if len(self.demo_outcomes) == self.cfg.window:
            rate = float(np.mean(self.demo_outcomes))
            if rate > self.cfg.raise_above:
                self.difficulty = min(1.0, self.difficulty + self.cfg.step)
            elif rate < self.cfg.lower_below:
                self.difficulty = max(0.0, self.difficulty - self.cfg.step)
        return self.difficulty

    def state_dict(self) -> dict:
        return {
            "difficulty": self.difficulty,
            "demo_outcomes": list(self.demo_outcomes),
            "regular_outcomes": list(self.regular_outcomes),
        }

    def load_state_dict(self, state: dict) -> None:
        self.difficulty = float(state["difficulty"])
        self.demo_outcomes = deque(map(bool, state["demo_outcomes"]), maxlen=self.cfg.window)
        self.regular_outcomes = deque(map(bool, state["regular_outcomes"]), maxlen=self.cfg.window)
