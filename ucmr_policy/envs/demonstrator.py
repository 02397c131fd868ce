"""Scripted behaviours that drive the env in `continuous` mode: demonstrations and exploration.

* `ScriptedPourer` pours like a careful person: it brings the lip over the cup, tilts about
  the lip, keeps the flow near a chosen rate, and tilts back before the target (anticipating
  what is still on its way). `outcome="spill"` aims beside the cup; `outcome="overpour"` pours
  past the target, so the data tools can make the paper's 50/50 successful/failed demos.
* `WavingPerformer` moves an empty hand around the scene (the auxiliary images of §3.2).
* `RandomExplorer` moves and tilts the held container at random (robot exploration images).

All of them read privileged simulator state (volumes, geometry): they are demonstrators, not
learners. Randomness comes only from the generator they are given, so episodes are seeded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ucmr_policy.constants import OUTCOMES, TICK_S
from ucmr_policy.envs import flow
from ucmr_policy.envs.kinematics import tilt_rotation
from ucmr_policy.envs.pouring_env import PouringEnv

GRIPPER_PROTRUSION_M = 0.02  # a finger sticks out of the container's lower wall by this
TABLE_CLEARANCE_M = 0.015  # the tilted container's lowest edge stays this far above the table


def action_towards(env: PouringEnv, pos: np.ndarray, tilt: float) -> np.ndarray:
    """Continuous action that moves the commanded pose towards (pos, tilt) at most at full speed."""
    cfg = env.config
    step_m = cfg.max_speed_m_s * TICK_S
    step_tilt = np.radians(cfg.max_tilt_speed_deg_s) * TICK_S
    action = np.zeros(4)
    action[:3] = np.clip((pos - env.tool_pos) / step_m, -1.0, 1.0)
    action[3] = np.clip((tilt - env.tool_tilt) / step_tilt, -1.0, 1.0)
    return action


def lip_offset(env: PouringEnv, tilt: float) -> np.ndarray:
    """World offset from the container centre to its lip at a given tilt about y."""
    src = env.source
    return tilt_rotation(tilt) @ np.array([src.radius_m + src.wall_m, 0.0, src.height_m / 2])


@dataclass
class PourStyle:
    """The per-episode habits of a demonstrator (drawn with noise)."""

    flow_ml_s: float  # preferred stream rate
    lip_clearance_m: float  # lip height above the rim while pouring
    aim_offset: np.ndarray  # where the lip is held relative to the cup centre (x, y)
    slow_tilt_deg_s: float
    action_noise: float


class ScriptedPourer:
    """A privileged pouring controller; call `act()` once per env step until `done`."""

    def __init__(self, env: PouringEnv, rng: np.random.Generator, outcome: str = "success", action_noise: float = 0.03):
        if outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
        if env.action_mode != "continuous":
            raise ValueError("ScriptedPourer drives action_mode='continuous' envs")
        self.env, self.rng, self.outcome = env, rng, outcome
        cup = env.cup
        aim = rng.uniform(-0.25, 0.25, 2) * cup.radius_m
        if outcome == "spill":  # miss the cup: short of it, or beside it
            miss = cup.radius_m + cup.wall_m + rng.uniform(0.025, 0.05)
            aim = (
                np.array([-miss, 0.0])
                if rng.random() < 0.5
                else np.array([-0.3 * cup.radius_m, miss * rng.choice([-1.0, 1.0])])
            )
        self.style = PourStyle(
            flow_ml_s=rng.uniform(20.0, 35.0),
            lip_clearance_m=rng.uniform(0.015, 0.03),
            aim_offset=aim,
            slow_tilt_deg_s=rng.uniform(15.0, 25.0),
            action_noise=action_noise,
        )
        self.goal_ml = self._goal_ml()
        self._drift = np.zeros(2)
        self._start_tilt = self._flow_start_tilt() - np.radians(6.0)
        self.phase = "approach"
        self.done = False
        self._hold_ticks = 0

    def _goal_ml(self) -> float:
        env, rng = self.env, self.rng
        cap = env.cup.capacity_ml
        if env.task.quantitative:
            goal = env.target_ml
            if self.outcome == "overpour":
                goal = goal + rng.uniform(15.0, 40.0)
            return float(min(goal, cap - 0.5) if self.outcome != "overpour" else goal)
        if self.outcome == "overpour":
            return float(cap + rng.uniform(15.0, 40.0))  # runs over the rim
        return float(min(env.target_ml + rng.uniform(0.15, 0.35) * cap, 0.95 * cap))

    def _lip_target(self, pour_tilt: float) -> np.ndarray:
        """Lip position over the aim point (minus the learnt stream drift), high enough that the
        tilted container clears the table and the near rim of the cup."""
        env = self.env
        cup = env.cup
        rim_z = env.cup_center[2] + cup.height_m
        xy = env.cup_center[:2] + self.style.aim_offset - self._drift
        # The container's lower wall falls behind the lip at cot(tilt) per metre.
        past_near_rim = max(xy[0] - (env.cup_center[0] - cup.radius_m - cup.wall_m), 0.0)
        past_near_rim += GRIPPER_PROTRUSION_M
        wall_drop = past_near_rim / np.tan(max(pour_tilt, np.radians(20.0)))
        lowest_edge = env.source.height_m * max(np.cos(pour_tilt), 0.0)
        z = max(rim_z + self.style.lip_clearance_m + wall_drop, TABLE_CLEARANCE_M + lowest_edge)
        return np.array([xy[0], xy[1], z])

    def act(self) -> np.ndarray:
        """The next continuous action: the current phase's move plus the pourer's action noise."""
        if self.phase == "pour" and self._pour_is_over():
            self.phase = "return"
        move = {"approach": self._approach, "pour": self._pour, "return": self._return, "retreat": self._retreat}
        action = move[self.phase]()
        noise = self.rng.normal(0.0, self.style.action_noise, 4)
        return np.clip(action + noise, -1.0, 1.0).astype(np.float32)

    def _approach(self) -> np.ndarray:
        """Centre such that the lip sits over the aim point just before the flow begins; come in
        from above so the container never sweeps through the cup."""
        env = self.env
        start_tilt = self._start_tilt
        pos = self._lip_target(start_tilt) - lip_offset(env, start_tilt)
        above = pos + np.array([0.0, 0.0, 0.04])
        horizontal_gap = np.linalg.norm(pos[:2] - env.tool_pos[:2])
        # Descend only once nearly tilted: tilting on the way down swings the container's bottom into
        # the near rim when the pour is steep (sand) and the start is close to the cup.
        tilted = abs(start_tilt - env.tool_tilt) < np.radians(10.0)
        action = action_towards(env, pos if horizontal_gap <= 0.01 and tilted else above, start_tilt)
        if np.linalg.norm(pos - env.tool_pos) < 2e-3 and abs(start_tilt - env.tool_tilt) < 1e-3:
            self.phase = "pour"
        return action

    def _poured_ml(self) -> float:
        """A careful pourer counts what reached the cup; the failing ones count all poured."""
        vol = self.env.volumes
        return vol.in_target if self.outcome == "success" else vol.in_target + vol.spilled

    def _pour_is_over(self) -> bool:
        """Time to tilt back: what is still on its way would reach the goal, or the source is empty."""
        env = self.env
        remaining_goal = self.goal_ml - self._poured_ml()
        return remaining_goal <= env.stream_flow_ml_s * TICK_S * 1.5 or env.volumes.remaining < 1.0

    def _pour(self) -> np.ndarray:
        """Tilt about the lip to hold the flow near the preferred rate, slowing down near the goal
        so tilting back stops the stream within a millilitre; steer the stream onto the aim point."""
        env = self.env
        tilt = env.tool_tilt
        wanted = float(np.clip((self.goal_ml - self._poured_ml()) * 1.2, 3.0, self.style.flow_ml_s))
        flow_now = env.stream_flow_ml_s
        stream = env.stream
        if stream is not None:  # steer the stream's rim crossing onto the aim point
            aim = env.cup_center[:2] + self.style.aim_offset
            self._drift = np.clip(self._drift + 0.5 * (stream.rim_point[:2] - aim), -0.06, 0.06)
        rate = np.radians(self.style.slow_tilt_deg_s) * TICK_S
        if flow_now < wanted:
            new_tilt = tilt + rate
        elif flow_now > 1.5 * wanted:
            new_tilt = tilt - 0.3 * rate
        else:
            new_tilt = tilt
        new_tilt = min(new_tilt, np.radians(130.0))
        pos = self._lip_target(self._start_tilt) - lip_offset(env, new_tilt)
        return action_towards(env, pos, new_tilt)

    def _return(self) -> np.ndarray:
        """Tilt back at full speed, rising first wherever the swinging bottom would hit the cup."""
        env = self.env
        tilt = env.tool_tilt
        next_tilt = max(tilt - np.radians(env.config.max_tilt_speed_deg_s) * TICK_S, 0.0)
        needed_z = self._clear_of_cup_z(next_tilt)
        if env.tool_pos[2] < needed_z - 1e-3:
            action = action_towards(env, np.array([*env.tool_pos[:2], needed_z]), tilt)
            if env.volumes.remaining > 0:  # still pouring while rising: keep the stream short
                action[3] = -0.3
        else:
            action = action_towards(env, env.tool_pos, 0.0)
            action[3] = -1.0
        if tilt <= 1e-3:
            self.phase = "retreat"
            self._retreat_goal = env.tool_pos + np.array([-0.05, 0.0, 0.03])
        return action

    def _retreat(self) -> np.ndarray:
        """Back off, then hold still until the last drops have landed."""
        env = self.env
        action = action_towards(env, self._retreat_goal, 0.0)
        if np.linalg.norm(self._retreat_goal - env.tool_pos) < 2e-3:
            self._hold_ticks += 1
            self.done = self._hold_ticks >= 4
        return action

    def _clear_of_cup_z(self, tilt: float) -> float:
        """Lowest container-centre height at which the tilted container clears the cup rim."""
        src = self.env.source
        half_extent = (src.height_m / 2) * abs(np.cos(tilt)) + (src.radius_m + src.wall_m + GRIPPER_PROTRUSION_M) * abs(
            np.sin(tilt)
        )
        return float(self.env.cup_center[2] + self.env.cup.height_m + TABLE_CLEARANCE_M + half_extent)

    def _flow_start_tilt(self) -> float:
        """Smallest tilt (rad) at which the current contents reach the lip."""
        env = self.env
        grid = np.radians(np.arange(0.0, 135.0, 0.5))
        for theta in grid:
            if flow.retained_capacity_ml(env.source, env.material, theta) < env.volumes.remaining:
                return float(theta)
        return float(grid[-1])


class WavingPerformer:
    """Empty-handed random arm motion around the scene (auxiliary images for the mixup)."""

    def __init__(self, env: PouringEnv, rng: np.random.Generator):
        if env.action_mode != "continuous":
            raise ValueError("WavingPerformer drives action_mode='continuous' envs")
        self.env, self.rng = env, rng
        self._goal = self._new_goal()
        self.done = False

    def _new_goal(self) -> tuple[np.ndarray, float]:
        rim = self.env.cup_center + [0.0, 0.0, self.env.cup.height_m]
        pos = rim + self.rng.uniform([-0.28, -0.12, 0.06], [0.05, 0.12, 0.25])
        return pos, float(np.radians(self.rng.uniform(-35.0, 35.0)))

    def act(self) -> np.ndarray:
        pos, tilt = self._goal
        if np.linalg.norm(pos - self.env.tool_pos) < 5e-3:
            self._goal = self._new_goal()
        return action_towards(self.env, pos, tilt).astype(np.float32)


class RandomExplorer:
    """Correlated random end-effector motion while holding the container (robot exploration)."""

    def __init__(self, env: PouringEnv, rng: np.random.Generator, persistence: float = 0.9):
        if env.action_mode != "continuous":
            raise ValueError("RandomExplorer drives action_mode='continuous' envs")
        self.env, self.rng, self.persistence = env, rng, persistence
        self._action = np.zeros(4)
        self.done = False

    def act(self) -> np.ndarray:
        fresh = self.rng.uniform(-1.0, 1.0, 4)
        fresh[3] += 0.15  # a slight bias to tilting forward, so exploration also pours
        self._action = self.persistence * self._action + (1 - self.persistence) * fresh * 3.0
        return np.clip(self._action, -1.0, 1.0).astype(np.float32)
