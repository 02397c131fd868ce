"""Gymnasium environment: a UR5 or a human arm pours water or sand into a cup, with sound.

One control tick is 50 ms (the paper's 20 Hz frames and 50 ms audio windows). In the paper's
default `discrete` mode an action is a macro move (+-x towards the cup, +-z, +-tilt) held for
`macro_duration_s` while the flow goes on; `continuous` mode takes an end-effector velocity per
tick. Each tick: IK -> position servos -> MuJoCo -> flow model -> acoustics.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from ucmr_policy.audio.labels import LABEL_NAMES, label_from_flows
from ucmr_policy.audio.synthesis import AudioConfig, PouringSynth, TickAcoustics
from ucmr_policy.envs import flow
from ucmr_policy.envs.kinematics import DampedLeastSquaresIK, tilt_rotation
from ucmr_policy.envs.render import MaterialView, draw_material
from ucmr_policy.envs.scene import (
    CUP_POS,
    HIDDEN_GROUP,
    TABLE_Z,
    build_scene_xml,
    performer_handles,
)
from ucmr_policy.envs.specs import MATERIALS, CupSpec, SourceSpec, resolve_cup, resolve_task
from ucmr_policy.physics import air_column_m, fill_height_m

PERFORMERS = ("robot", "human")
ACTION_MODES = ("discrete", "discrete_onehot", "continuous")
MODES = ("pour", "wave")
# Discrete macro actions (paper §4.1.2: a six-way action); "x" points from the start towards the cup.
MACRO_ACTIONS = ("+x", "-x", "+z", "-z", "+tilt", "-tilt")
TICK_S = 0.05
JOINT_OBS_DIM = 7  # UR5: 6 joints + gripper opening; human: 7 joints

# Relaxed postures (found once by IK from the start pose); also the IK warm start.
REST_QPOS = {
    "robot": np.array([-1.024, -1.35, -2.448, -2.486, -1.024, 1.571]),
    "human": np.array([-0.65, -0.467, -0.719, -1.47, -0.924, 0.57, 0.175]),
}
GRIPPER_CLOSED = 0.0  # finger slide position when holding the container
GRIPPER_OPEN = 0.03


@dataclass(frozen=True)
class Workspace:
    """Bounds of the commanded container pose; commands beyond them are clipped, not errors."""

    low: np.ndarray = field(default_factory=lambda: np.array([0.22, -0.22, 0.02]))
    high: np.ndarray = field(default_factory=lambda: np.array([0.72, 0.22, 0.42]))
    tilt_low: float = np.radians(-45.0)
    tilt_high: float = np.radians(135.0)


@dataclass(frozen=True)
class PouringConfig:
    """Every tunable of the environment, so presets are data, not code edits."""

    macro_duration_s: float = 1.0  # how long a discrete action is held
    macro_move_m: float = 0.05
    macro_tilt_deg: float = 15.0
    max_speed_m_s: float = 0.2  # continuous action +-1 maps to this ...
    max_tilt_speed_deg_s: float = 90.0  # ... and this
    start_offset: tuple[float, float, float] = (-0.15, 0.0, 0.10)  # from the cup rim centre
    start_jitter_m: float = 0.01
    physics_substeps: int = 25  # 25 x 2 ms = one 50 ms tick
    ik_iterations: int = 8


class PouringEnv(gym.Env):
    """Pour from a held container into a target cup; observations are image, sound and joints."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task: str = "water",
        performer: str = "robot",
        cup: str | CupSpec = "white_200ml",
        image_size: int = 96,
        action_mode: str = "discrete",
        render_mode: str | None = "rgb_array",
        sample_rate: int = 48_000,
        max_episode_steps: int | None = None,
        target_fraction: float | None = None,
        source: SourceSpec | None = None,
        config: PouringConfig | None = None,
        observe_pixels: bool = True,
    ):
        self.task = resolve_task(task, target_fraction)
        self.material = MATERIALS[self.task.material]
        self.cup = resolve_cup(cup)
        self.source = source or SourceSpec()
        if performer not in PERFORMERS:
            raise ValueError(f"performer must be one of {PERFORMERS}, got {performer!r}")
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        if not isinstance(image_size, (int, np.integer)) or not 16 <= image_size <= 512:
            raise ValueError(f"image_size must be an int in [16, 512], got {image_size!r}")
        if not isinstance(sample_rate, (int, np.integer)) or not 8_000 <= sample_rate <= 192_000:
            raise ValueError(f"sample_rate must be an int in [8000, 192000], got {sample_rate!r}")
        self.config = config or PouringConfig()
        self.workspace = Workspace()
        if self.config.macro_duration_s < TICK_S:
            raise ValueError(f"config.macro_duration_s must be >= {TICK_S}")
        if max_episode_steps is not None and max_episode_steps <= 0:
            raise ValueError(f"max_episode_steps must be positive, got {max_episode_steps!r}")
        self.default_performer = performer
        self.action_mode = action_mode
        self.render_mode = render_mode
        self.image_size = int(image_size)
        # Without pixels (state/audio-only RL, fast tests) the image observation stays black.
        self.observe_pixels = bool(observe_pixels)
        self.sample_rate = int(sample_rate)
        self.window_samples = int(round(TICK_S * self.sample_rate))
        self._max_episode_steps = max_episode_steps or (10 if action_mode != "continuous" else 300)
        self.max_episode_steps = self._max_episode_steps
        self.task_description = f"pour {self.material.name} into the cup"

        self.model = mujoco.MjModel.from_xml_string(build_scene_xml(self.cup, self.source, image_size))
        self.data = mujoco.MjData(self.model)
        self.handles = {p: performer_handles(self.model, p) for p in PERFORMERS}
        self.ik = {p: DampedLeastSquaresIK(self.model, self.handles[p], REST_QPOS[p]) for p in PERFORMERS}
        self._geom_group = self.model.geom_group.copy()
        self._geom_contype = self.model.geom_contype.copy()
        self._geom_conaffinity = self.model.geom_conaffinity.copy()
        self._world_geoms = {
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("table", "target_cup_collider")
        }
        self._performer_geom_sets = {p: set(self.handles[p].geom_ids.tolist()) for p in PERFORMERS}
        self.cup_center = CUP_POS.copy()
        self._renderer: mujoco.Renderer | None = None
        self._scene_option = mujoco.MjvOption()
        self._scene_option.geomgroup[HIDDEN_GROUP] = 0
        self.synth = PouringSynth(AudioConfig(sample_rate=self.sample_rate), np.random.default_rng(0))

        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Box(0, 255, (image_size, image_size, 3), np.uint8),
                "audio": spaces.Box(-1.0, 1.0, (self.window_samples,), np.float32),
                "agent_pos": spaces.Box(-2 * np.pi, 2 * np.pi, (JOINT_OBS_DIM,), np.float32),
            }
        )
        if action_mode == "discrete":
            self.action_space = spaces.Discrete(len(MACRO_ACTIONS))
        elif action_mode == "discrete_onehot":  # LeRobot passes (B, action_dim) float arrays
            self.action_space = spaces.Box(0.0, 1.0, (len(MACRO_ACTIONS),), np.float32)
        else:  # (dx, dy, dz, dtilt) as fractions of the maximum speeds
            self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._reset_state()

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        self.performer = self.default_performer
        self.mode = "pour"
        self.volumes = flow.Volumes(self.task.initial_ml, self.task.initial_ml)
        self.target_ml = self.task.target_ml(self.cup)
        self.tool_pos = np.zeros(3)
        self.tool_tilt = 0.0
        self.steps = 0
        self.collided = False
        self._q_cmd = REST_QPOS[self.performer].copy()
        self._last_lip = None
        self._stream: flow.StreamPath | None = None
        self._stream_flow_ml_s = 0.0
        self._puddle_sum = np.zeros(3)
        self._last_frame: np.ndarray | None = None
        self._last_window = np.zeros(self.window_samples, np.float32)
        self._last_label = 0

    @property
    def h(self):
        return self.handles[self.performer]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"performer", "mode", "target_fraction", "start_pos"}
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(unknown)}; expected performer, mode, target_fraction, start_pos"
            )
        self._reset_state()
        if "target_fraction" in options:
            self.task = resolve_task(self.task.name, options["target_fraction"])
            self.target_ml = self.task.target_ml(self.cup)
        self.performer = options.get("performer", self.default_performer)
        if self.performer not in PERFORMERS:
            raise ValueError(f"performer must be one of {PERFORMERS}, got {self.performer!r}")
        self.mode = options.get("mode", "pour")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.mode == "wave":  # empty-handed: nothing to pour
            self.volumes = flow.Volumes(0.0, 0.0)
        self._apply_visibility()

        if "start_pos" in options:
            start = np.asarray(options["start_pos"], dtype=float)
            if start.shape != (3,) or not np.all(np.isfinite(start)):
                raise ValueError(f"start_pos must be 3 finite numbers, got {options['start_pos']!r}")
        else:
            rim = self.cup_center + [0.0, 0.0, self.cup.height_m]
            jitter = self.np_random.uniform(-1, 1, 3) * self.config.start_jitter_m
            start = rim + np.asarray(self.config.start_offset) + jitter
        ws = self.workspace
        self.tool_pos = np.clip(start, ws.low, ws.high)
        self.tool_tilt = 0.0

        mujoco.mj_resetData(self.model, self.data)
        for p in PERFORMERS:  # park the other performer at its rest posture
            self.data.qpos[self.handles[p].qpos_adr] = REST_QPOS[p]
            self.data.ctrl[self.handles[p].actuator_ids] = REST_QPOS[p]
        q, err = self.ik[self.performer].solve(
            REST_QPOS[self.performer], self.tool_pos, tilt_rotation(0.0), iterations=200
        )
        if err > 1e-3:
            raise ValueError(f"start_pos {self.tool_pos.tolist()} is out of the {self.performer}'s reach")
        self._q_cmd = q
        self.data.qpos[self.h.qpos_adr] = q
        self.data.ctrl[self.h.actuator_ids] = q
        grip = GRIPPER_CLOSED if self.mode == "pour" else GRIPPER_OPEN
        self.data.qpos[self.h.extra_qpos_adr] = grip
        self.data.ctrl[self.h.extra_actuator_ids] = grip
        mujoco.mj_forward(self.model, self.data)
        self._last_lip, _, self._last_tilt = self._lip_and_direction()
        self.synth.reset(np.random.default_rng(self.np_random.integers(2**63)))
        self._render_frame()
        return self._observation(), self._info(np.zeros(0, np.float32))

    def _apply_visibility(self) -> None:
        """Show and collide only the active performer (and its container when pouring)."""
        m = self.model
        m.geom_group[:] = self._geom_group
        m.geom_contype[:] = self._geom_contype
        m.geom_conaffinity[:] = self._geom_conaffinity
        for p in PERFORMERS:
            hidden = (
                self.handles[p].geom_ids
                if p != self.performer
                else (self.handles[p].container_geom_ids if self.mode == "wave" else [])
            )
            hidden = np.asarray(hidden, dtype=int)
            m.geom_group[hidden] = HIDDEN_GROUP
            m.geom_contype[hidden] = 0
            m.geom_conaffinity[hidden] = 0

    # ------------------------------------------------------------------ stepping
    def _validate_action(self, action) -> np.ndarray | int:
        if self.action_mode == "discrete":
            arr = np.asarray(action)
            if arr.size != 1 or not np.issubdtype(arr.dtype, np.number):
                raise ValueError(f"action must be one integer in [0, {len(MACRO_ACTIONS)}), got {action!r}")
            value = float(arr.reshape(()))
            if not np.isfinite(value) or value != int(value) or not 0 <= value < len(MACRO_ACTIONS):
                raise ValueError(f"action must be one integer in [0, {len(MACRO_ACTIONS)}), got {action!r}")
            return int(value)
        shape = self.action_space.shape
        arr = np.asarray(action, dtype=np.float64)
        if arr.shape != shape:
            raise ValueError(f"action must have shape {shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"action must be finite, got {arr.tolist()}")
        low, high = self.action_space.low, self.action_space.high
        if np.any(arr < low - 1e-6) or np.any(arr > high + 1e-6):
            raise ValueError(f"action out of range [{low.min()}, {high.max()}]: {arr.tolist()}")
        if self.action_mode == "discrete_onehot":
            return int(np.argmax(arr))
        return np.clip(arr, low, high)

    def _macro_plan(self, index: int) -> list[tuple[np.ndarray, float]]:
        """Per-tick (position, tilt) targets that move linearly over the macro duration."""
        cfg = self.config
        delta, dtilt = np.zeros(3), 0.0
        name = MACRO_ACTIONS[index]
        sign = 1.0 if name[0] == "+" else -1.0
        if name[1:] == "x":
            delta[0] = sign * cfg.macro_move_m
        elif name[1:] == "z":
            delta[2] = sign * cfg.macro_move_m
        else:
            dtilt = sign * np.radians(cfg.macro_tilt_deg)
        n_ticks = int(round(cfg.macro_duration_s / TICK_S))
        n_move = max(n_ticks // 2, 1)  # move during the first half, then hold while it flows
        start_pos, start_tilt = self.tool_pos.copy(), self.tool_tilt
        plan = []
        for k in range(1, n_ticks + 1):
            frac = min(k / n_move, 1.0)
            plan.append((start_pos + frac * delta, start_tilt + frac * dtilt))
        return plan

    def step(self, action):
        if self._last_frame is None:
            raise RuntimeError("call reset() before step()")
        act = self._validate_action(action)
        if isinstance(act, int):
            plan = self._macro_plan(act)
        else:
            cfg = self.config
            pos = self.tool_pos + act[:3] * cfg.max_speed_m_s * TICK_S
            tilt = self.tool_tilt + act[3] * np.radians(cfg.max_tilt_speed_deg_s) * TICK_S
            plan = [(pos, tilt)]
        chunks = []
        for pos, tilt in plan:
            chunks.append(self._tick(pos, tilt))
            if self.collided:
                break
        self.steps += 1
        self._render_frame()
        audio = np.concatenate(chunks) if chunks else np.zeros(0, np.float32)
        info = self._info(audio)
        terminated = bool(self.collided or (self.mode == "pour" and self.volumes.remaining <= 1e-9))
        truncated = bool(not terminated and self.steps >= self._max_episode_steps)
        reward = 1.0 if info["is_success"] and (terminated or truncated) else 0.0
        return self._observation(), reward, terminated, truncated, info

    def _tick(self, pos: np.ndarray, tilt: float) -> np.ndarray:
        """One 50 ms control tick; returns its audio samples."""
        ws = self.workspace
        self.tool_pos = np.clip(pos, ws.low, ws.high)
        self.tool_tilt = float(np.clip(tilt, ws.tilt_low, ws.tilt_high))
        q, _ = self.ik[self.performer].solve(
            self._q_cmd, self.tool_pos, tilt_rotation(self.tool_tilt), iterations=self.config.ik_iterations
        )
        self._q_cmd = q
        self.data.ctrl[self.h.actuator_ids] = q
        mujoco.mj_step(self.model, self.data, nstep=self.config.physics_substeps)
        if not np.all(np.isfinite(self.data.qpos)):
            raise RuntimeError("simulation diverged (non-finite qpos); please report this as a bug")
        self.collided = self.collided or self._performer_touches_world()
        return self._flow_and_sound()

    def _performer_touches_world(self) -> bool:
        geoms = self._performer_geom_sets[self.performer]
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if (g1 in geoms and g2 in self._world_geoms) or (g2 in geoms and g1 in self._world_geoms):
                return True
        return False

    def _lip_and_direction(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Lowest rim point of the held container, horizontal pour direction, and tilt angle."""
        d, h = self.data, self.h
        mat = d.site_xmat[h.center_site].reshape(3, 3)
        axis = mat[:, 2]
        tilt = float(np.arccos(np.clip(axis[2], -1.0, 1.0)))
        down = np.array([0.0, 0.0, -1.0]) - (-axis[2]) * axis  # -z projected on the rim plane
        norm = np.linalg.norm(down)
        radial = down / norm if norm > 1e-9 else mat[:, 0]
        rim_center = d.site_xpos[h.center_site] + axis * self.source.height_m / 2
        lip = rim_center + radial * (self.source.radius_m + self.source.wall_m)
        horizontal = np.array([radial[0], radial[1], 0.0])
        hn = np.linalg.norm(horizontal)
        return lip, (horizontal / hn if hn > 1e-9 else np.zeros(3)), tilt

    def _flow_and_sound(self) -> np.ndarray:
        lip, direction, tilt = self._lip_and_direction()
        self._last_tilt = tilt
        lip_velocity = (lip - self._last_lip) / TICK_S
        self._last_lip = lip
        out_ml, head = (0.0, 0.0)
        if self.mode == "pour":
            out_ml, head = flow.outflow_ml(self.source, self.material, self.volumes.remaining, tilt, TICK_S)
        air_before = air_column_m(self.volumes.in_target, self.cup.radius_m, self.cup.height_m)
        flow_in = flow_out = 0.0
        impact = 0.0
        self._stream = None
        if out_ml > 0.0:
            velocity = lip_velocity + direction * flow.exit_speed_m_s(self.material, head)
            level = fill_height_m(self.volumes.in_target, self.cup.radius_m)
            self._stream = flow.stream_path(lip, velocity, self.cup_center, self.cup, level, TABLE_Z)
            kept, spilled = self.volumes.transfer(out_ml, self._stream.lands_in_cup, self.cup.capacity_ml)
            flow_in, flow_out = kept / TICK_S, spilled / TICK_S
            impact = self._stream.impact_speed_m_s
            if spilled > 0:
                landing = (
                    self._stream.points[-1]
                    if not self._stream.lands_in_cup
                    else (self.cup_center + [self.cup.radius_m + 0.02, 0, 0])
                )
                self._puddle_sum += spilled * landing
        self._stream_flow_ml_s = out_ml / TICK_S
        air_after = air_column_m(self.volumes.in_target, self.cup.radius_m, self.cup.height_m)
        joint_speed = float(np.linalg.norm(self.data.qvel[self.h.dof_adr]))
        tick = TickAcoustics(
            duration_s=TICK_S,
            material=self.material.name,
            flow_in_ml_s=flow_in,
            flow_out_ml_s=flow_out,
            impact_speed_m_s=impact,
            air_column_start_m=air_before,
            air_column_end_m=air_after,
            cup_radius_m=self.cup.radius_m,
            joint_speed_rad_s=joint_speed,
        )
        samples = self.synth.render(tick)
        self._last_window = samples[-self.window_samples :].astype(np.float32)
        self._last_label = label_from_flows(flow_in, flow_out)
        return samples

    # ------------------------------------------------------------------ observation
    def _render_frame(self) -> None:
        if not self.observe_pixels:
            self._last_frame = np.zeros((self.image_size, self.image_size, 3), np.uint8)
            return
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.image_size, self.image_size)
        r = self._renderer
        r.update_scene(self.data, camera="main", scene_option=self._scene_option)
        draw_material(r.scene, self.material_view())
        self._last_frame = r.render()

    def material_view(self) -> MaterialView:
        spilled = self.volumes.spilled
        puddle_r = np.sqrt(spilled / 1e6 / (np.pi * 0.003)) if spilled > 0 else 0.0
        stream = self._stream
        return MaterialView(
            rgba=np.array(self.material.rgba),
            cup_center=self.cup_center,
            cup_radius_m=self.cup.radius_m,
            cup_level_m=fill_height_m(self.volumes.in_target, self.cup.radius_m),
            source_center=self.data.site_xpos[self.h.center_site].copy(),
            source_axis_mat=self.data.site_xmat[self.h.center_site].reshape(3, 3).copy(),
            source_radius_m=self.source.radius_m,
            source_height_m=self.source.height_m,
            source_volume_ml=self.volumes.remaining,
            stream_points=stream.points if stream is not None else None,
            stream_radius_m=float(np.clip(0.0015 + 0.0004 * np.sqrt(self._stream_flow_ml_s), 0.0015, 0.006)),
            puddle_center=(self._puddle_sum / spilled) if spilled > 0 else None,
            puddle_radius_m=float(min(puddle_r, 0.12)),
        )

    def _joint_obs(self) -> np.ndarray:
        obs = np.zeros(JOINT_OBS_DIM, np.float32)
        q = self.data.qpos[self.h.qpos_adr]
        obs[: len(q)] = q
        if len(q) < JOINT_OBS_DIM:  # the UR5's 7th entry is the gripper opening
            obs[len(q)] = self.data.qpos[self.h.extra_qpos_adr].sum()
        return obs

    def _observation(self) -> dict:
        return {
            "pixels": self._last_frame.copy(),
            "audio": np.clip(self._last_window, -1.0, 1.0).astype(np.float32),
            "agent_pos": self._joint_obs(),
        }

    def _info(self, audio_chunk: np.ndarray) -> dict:
        v = self.volumes
        flowing = self._stream_flow_ml_s >= 0.5
        success = (
            self.mode == "pour"
            and not self.collided
            and not flowing
            and self.task.is_success(v.in_target, v.spilled, self.cup)
        )
        return {
            "in_target_ml": float(v.in_target),
            "spilled_ml": float(v.spilled),
            "remaining_ml": float(v.remaining),
            "initial_ml": float(v.initial),
            "target_ml": float(self.target_ml),
            "audio_label": int(self._last_label),  # physics ground truth: for evaluating labelers only
            "audio_label_name": LABEL_NAMES[self._last_label],
            "audio_chunk": audio_chunk,
            "is_success": bool(success),
            "collision": bool(self.collided),
            "tilt_deg": float(np.degrees(self._last_tilt)),
            "lip_pos": self._last_lip.copy(),
            "flow_ml_s": float(self._stream_flow_ml_s),
            "performer": self.performer,
            "mode": self.mode,
        }

    def render(self):
        return None if self.render_mode is None else self._last_frame.copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
