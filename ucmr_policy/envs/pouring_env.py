"""Gymnasium environment: a UR5 or a human arm pours water or sand into a cup, with sound.

One control tick is `TICK_S` (the paper's 20 Hz frames and 50 ms audio windows). In the paper's
default `discrete` mode an action is a macro move (+-x towards the cup, +-z, +-tilt) held for
`macro_duration_s` while the flow goes on; `continuous` mode takes an end-effector velocity per
tick. Each tick: IK -> position servos -> MuJoCo -> flow model (`flow.Pour`) -> acoustics. A step
renders one frame at its end; its observation holds that frame, the last tick's audio window and
the joint positions, and `info` the simulator's truth (for evaluation, never a policy input).

The reward is sparse: 1 when an episode ends in success, else 0 (`PouringEnv.reward`).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from ucmr_policy.audio.labels import FLOW_LABEL_THRESHOLD_ML_S, label_from_flows
from ucmr_policy.audio.synthesis import AudioConfig, PouringSynth, TickAcoustics
from ucmr_policy.constants import (
    ACTION_MODES,
    CONTINUOUS_ACTION_DIM,
    CONTINUOUS_EPISODE_TICKS,
    DEFAULT_CUP,
    DEFAULT_IMAGE_SIZE,
    DEFAULT_SAMPLE_RATE,
    EPISODE_MACRO_STEPS,
    FPS,
    LABEL_NAMES,
    MACRO_ACTIONS,
    MACRO_DURATION_S,
    N_MACRO_ACTIONS,
    OBS_AGENT_POS,
    OBS_AUDIO,
    OBS_PIXELS,
    PERFORMERS,
    STATE_DIM,
    TICK_S,
    window_samples,
)
from ucmr_policy.envs import flow
from ucmr_policy.envs.kinematics import DampedLeastSquaresIK, tilt_quat
from ucmr_policy.envs.render import MaterialView, draw_material
from ucmr_policy.envs.scene import (
    CAMERA_NAME,
    CUP_POS,
    HIDDEN_GROUP,
    TABLE_Z,
    PerformerHandles,
    build_scene_xml,
    performer_handles,
)
from ucmr_policy.envs.specs import MATERIALS, CupSpec, MaterialSpec, SourceSpec, resolve_cup, resolve_task
from ucmr_policy.envs.variation import SceneHandles, SceneSample, SceneVariation, resolve_scene
from ucmr_policy.physics import air_column_m, fill_height_m

MODES = ("pour", "wave")  # holding the container, or empty-handed (auxiliary images)
RESET_OPTIONS = ("performer", "mode", "target_fraction", "start_pos", "start_state", "elapsed_steps")
# lerobot-eval marks each new rollout with this reset option; it means nothing to the simulator.
IGNORED_RESET_OPTIONS = ("lerobot_new_rollout",)

# Relaxed postures (found once by IK from the start pose); also the IK warm start.
REST_QPOS = {
    "robot": np.array([-1.024, -1.35, -2.448, -2.486, -1.024, 1.571]),
    "human": np.array([-0.65, -0.467, -0.719, -1.47, -0.924, 0.57, 0.175]),
}
GRIPPER_CLOSED = 0.0  # finger slide position when holding the container
GRIPPER_OPEN = 0.03
START_IK_ITERATIONS = 200  # reset solves from the rest posture, far from the start pose
START_REACH_TOLERANCE_M = 1e-3


@dataclass(frozen=True)
class Workspace:
    """Bounds of the commanded container pose; commands beyond them are clipped, not errors."""

    low: np.ndarray = field(default_factory=lambda: np.array([0.22, -0.22, 0.02]))
    high: np.ndarray = field(default_factory=lambda: np.array([0.72, 0.22, 0.42]))
    tilt_low: float = np.radians(-45.0)
    tilt_high: float = np.radians(135.0)


@dataclass(frozen=True)
class PourState:
    """Where the container is and where the material is: enough to start an episode mid-pour.

    `PouringEnv.pour_state()` reads it at any moment (of any performer); `reset(options={"start_state":
    state})` puts the episode's performer there, so a robot can start from a human demo's moment
    (ACGD's demo resets). The stream and the sound start afresh from that pose.
    """

    tool_pos: tuple[float, float, float]
    tool_tilt_rad: float
    remaining_ml: float
    in_target_ml: float
    spilled_ml: float
    spill_moment: tuple[float, float, float] = (0.0, 0.0, 0.0)  # sum of spilled ml x where they landed


@dataclass
class EnvSnapshot:
    """A copy of everything that decides what a `PouringEnv` does next (`snapshot()` / `restore()`):
    the MuJoCo data, the flow model, the synthesiser, the env's random generator and its own state."""

    data: mujoco.MjData
    pour: flow.Pour
    synth: PouringSynth
    rng_state: dict
    fields: dict


# The env's own attributes that change during an episode (the rest is fixed at construction).
SNAPSHOT_FIELDS = (
    "performer", "mode", "task", "target_ml", "tool_pos", "tool_tilt", "steps", "collided",
    "_q_cmd", "_last_frame", "_window", "_label", "scene_sample",
)  # fmt: skip


@dataclass(frozen=True)
class PouringConfig:
    """Every tunable of the environment, so presets are data, not code edits."""

    macro_duration_s: float = MACRO_DURATION_S  # how long a discrete action is held
    macro_move_m: float = 0.05
    # 10 deg steps: the flow turns on near 60 deg and a policy can stop it in a band that fills the
    # 200 ml cup to 90-185 ml; with 15 deg steps only exactly five tilts from upright succeeded.
    macro_tilt_deg: float = 10.0
    max_speed_m_s: float = 0.2  # continuous action +-1 maps to this ...
    max_tilt_speed_deg_s: float = 90.0  # ... and this
    # From the cup rim centre: close enough that the stream of a tilt from the start lands in the cup
    # from its first drops (at -0.15 m the onset fell short and spilled 2-14 ml, near the 5 ml limit).
    start_offset: tuple[float, float, float] = (-0.12, 0.0, 0.10)
    # A discrete-mode pour of a granular material starts here instead (`macro_start`): its stream
    # leaves the lip slowly and falls nearly straight down from a container tilted 33 deg further, so from
    # water's offset every stream of the tilt / hold grammar landed short of the cup; chosen on validation
    # seeds by that grammar's successes (`python -m recipes.start_sweep`, results/start_sweep_cpu.md).
    # Continuous-mode episodes (the human demos) start upright at `start_offset` for every material.
    granular_macro_start_offset: tuple[float, float, float] = (-0.045, 0.0, 0.10)
    start_jitter_m: float = 0.01
    # Discrete-mode pour episodes start with the container tilted this far, ready to pour (water starts
    # to flow near 60 deg): from upright, six of the ten 1 s steps went on tilting before anything
    # could be seen or heard, and the reward, image and sound alike, cannot tell 10 deg from 50 deg.
    # Measured from the material's surface (`macro_start`): sand (repose 33 deg) starts at 73 deg,
    # as far from its own flow onset as water is from its; from 40 deg no sequence of the ten steps
    # poured sand without spilling (recipes.solvability).
    macro_start_tilt_deg: float = 40.0
    physics_substeps: int = 25  # 25 x 2 ms = one 50 ms tick
    ik_iterations: int = 8

    def macro_start(self, material: MaterialSpec) -> tuple[tuple[float, float, float], float]:
        """Where a discrete-mode pour reset puts the container (offset from the cup's rim centre, before
        the jitter) and its tilt in degrees: `macro_start_tilt_deg` past the tilt at which the material's
        surface lies along the container's cross-section (flow.effective_tilt)."""
        offset = self.granular_macro_start_offset if material.granular else self.start_offset
        return offset, self.macro_start_tilt_deg + material.repose_angle_deg


class PouringEnv(gym.Env):
    """Pour from a held container into a target cup, observed through a camera, a microphone and the joints.

    ## Description

    A performer (a UR5 with a parallel gripper, or a human arm) holds a source container of water or
    sand above a target cup on a table and pours. Each control tick (`TICK_S`) turns the commanded
    container pose into joint targets by IK, steps MuJoCo, moves the material with the flow model
    (`flow.Pour`) and renders the tick's sound (`PouringSynth`); a step renders one camera frame at
    its end. Three tasks are registered: `ucmr_policy/PourWater-v0`, `ucmr_policy/PourQuantitative-v0`
    and `ucmr_policy/PourSand-v0` (`ENV_TASKS`); the task decides the material and what counts as
    success (`TaskSpec.is_success`). The physics is described in docs/simulation.md.

    ## Action Space

    The space depends on `action_mode` (one of `ACTION_MODES`):

    | `action_mode` | Space | One step | Default `max_episode_steps` |
    |---|---|---|---|
    | `"discrete"` | `Discrete(N_MACRO_ACTIONS)` | a macro action | `EPISODE_MACRO_STEPS` |
    | `"discrete_onehot"` | `Box(0.0, 1.0, (N_MACRO_ACTIONS,), float32)` | a macro action | `EPISODE_MACRO_STEPS` |
    | `"continuous"` | `Box(-1.0, 1.0, (CONTINUOUS_ACTION_DIM,), float32)` | a tick | `CONTINUOUS_EPISODE_TICKS` |

    `"discrete"` is the paper's six-way action (§4.1.2), `N_MACRO_ACTIONS` (= 6) macro actions. One
    is held for `PouringConfig.macro_duration_s` seconds (default `MACRO_DURATION_S` (= 1.0)), run as
    ticks of `TICK_S`: the pose moves linearly over the first half and holds for the second while the
    material goes on flowing. The macro actions, in index order (`MACRO_ACTIONS`; "x" points from the
    start towards the cup):

    | Index | Macro action | Move |
    |---|---|---|
    | 0 | `+x` | `PouringConfig.macro_move_m` towards the cup |
    | 1 | `-x` | `PouringConfig.macro_move_m` away from the cup |
    | 2 | `+z` | `PouringConfig.macro_move_m` up |
    | 3 | `-z` | `PouringConfig.macro_move_m` down |
    | 4 | `+tilt` | `PouringConfig.macro_tilt_deg` more tilt (towards pouring) |
    | 5 | `-tilt` | `PouringConfig.macro_tilt_deg` less tilt |

    `"discrete_onehot"` takes the same macro actions as a float vector (LeRobot passes
    `(batch, action_dim)` arrays); the largest entry picks the action. `"continuous"` takes
    `(dx, dy, dz, dtilt)` (`CONTINUOUS_ACTION_NAMES`) per tick as fractions of
    `PouringConfig.max_speed_m_s` and `PouringConfig.max_tilt_speed_deg_s`. In every mode the
    commanded pose is clipped to `Workspace` (a command beyond it is not an error); an action outside
    its space raises `ValueError`.

    ## Observation Space

    A `Dict` (`image_size` and `sample_rate` are the constructor's arguments):

    | Key | Space | What |
    |---|---|---|
    | `"pixels"` | `Box(0, 255, (image_size, image_size, 3), uint8)` | the camera frame at the step's end |
    | `"audio"` | `Box(-1.0, 1.0, (window_samples(sample_rate),), float32)` | the last tick's audio window |
    | `"agent_pos"` | `Box(-2 * pi, 2 * pi, (STATE_DIM,), float32)` | joint positions (below) |

    `"pixels"` stays black with `observe_pixels=False`. `"agent_pos"` holds the UR5's six joints and
    its gripper opening, or the human arm's seven joints.

    The keys are `OBS_PIXELS`, `OBS_AUDIO` and `OBS_AGENT_POS`. The whole step's audio (one macro
    action's ticks, padded with silence when a touch cuts the action short; silence at reset) is in
    `info["audio_chunk"]`, `chunk_samples` long.

    `info` holds the simulator's truth, for evaluation only, never a policy's or a reward model's
    input:

    | Key | What |
    |---|---|
    | `"in_target_ml"` | material in the target cup |
    | `"spilled_ml"` | material on the table (including the cup's overflow) |
    | `"remaining_ml"` | material still in the source |
    | `"initial_ml"` | material in the source at reset |
    | `"target_ml"` | the task's volume in this cup (`TaskSpec.target_ml`) |
    | `"audio_label"` | the last window's ground-truth label (`label_from_flows`) |
    | `"audio_label_name"` | its name (`LABEL_NAMES`) |
    | `"audio_chunk"` | the step's audio (see above) |
    | `"is_success"` | whether the episode is a success (see Rewards) |
    | `"collision"` | whether the performer has touched the table or the cup |
    | `"tilt_deg"` | the container's tilt |
    | `"lip_pos"` | the container's lowest rim point |
    | `"flow_ml_s"` | what left the source during the last tick |
    | `"performer"` | the episode's performer |
    | `"mode"` | the episode's mode (`MODES`) |

    ## Rewards

    The env's own reward (`PouringEnv.reward`) is sparse: 1 on the step that ends an episode in
    success, else 0. An episode is a success when it pours (mode `"pour"`), the performer has touched
    nothing, the material has stopped flowing (the last tick's outflow is under
    `FLOW_LABEL_THRESHOLD_ML_S`) and the task's volumes hold (`TaskSpec.is_success`: at most
    `spill_tolerance_ml` spilled, and at least `min_fill_fraction` of the cup, or the quantitative
    task's `target_fraction` within `tolerance_ml`). In the discrete modes `info["is_success"]` is
    False on every step that does not end the episode: a macro episode is judged when it ends.

    Learning does not read this reward, nor any truth key of `info`: our policies learn from the
    multimodal reward model on what the robot perceives (`rewards.MultimodalReward` on the frames and
    `info["audio_chunk"]`; see `rl.rollout`). The env's reward and `info["is_success"]` are for
    evaluation.

    ## Starting State

    `reset(seed=..., options=...)` accepts the options `RESET_OPTIONS`:

    | Option | Effect |
    |---|---|
    | `"performer"` | who acts this episode (one of `PERFORMERS`; default: the constructor's `performer`) |
    | `"mode"` | `"pour"` (holding the container) or `"wave"` (empty-handed, nothing to pour) |
    | `"target_fraction"` | the quantitative task's target for this episode, a fraction of the cup |
    | `"start_pos"` | the container's start position (3 numbers, metres), instead of the drawn one |
    | `"start_state"` | a `PourState` (pose and volumes) to start from, e.g. a moment of a demo |
    | `"elapsed_steps"` | steps already counted against `max_episode_steps` (a start mid-episode) |

    Without `start_pos` or `start_state` the container starts at an offset from the cup's rim centre
    plus a uniform jitter of up to `PouringConfig.start_jitter_m` per axis, drawn from the seed.
    A discrete-mode pour starts at `PouringConfig.macro_start(material)`: offset `start_offset`
    (`granular_macro_start_offset` for sand), tilted `macro_start_tilt_deg` past the material's
    angle of repose, ready to pour. Continuous-mode and wave episodes start upright at
    `start_offset`. The source holds the task's `TaskSpec.initial_ml` (nothing in a wave episode).
    With `scene` other than `"none"` the lighting, colours and camera are drawn from the seed too
    (`SceneVariation`). The sound's random generator is seeded from the env's.

    ## Episode End

    1. Termination: the performer touches the table or the target cup: the episode ends at once, a
       failure (`info["collision"]`; the rest of a macro action is not run).
    2. Termination: a pour episode's source is empty.
    3. Truncation: `max_episode_steps` steps have passed (see Action Space for the defaults: a
       discrete episode is `EPISODE_MACRO_STEPS` (= 10) macro actions, paper §4.1.3). The env truncates
       itself; no `TimeLimit` wrapper is registered.

    ## Arguments

    Keyword arguments of `PouringEnv(...)` and of `gym.make(env_id, ...)`:

    * `task` (`str`, default `"water"`): one of `TASK_NAMES`; the material and the success rule.
    * `performer` (`str`, default `"robot"`): who acts when `reset` names nobody; one of `PERFORMERS`.
    * `cup` (`str | CupSpec`, default `DEFAULT_CUP`): the target cup, a name of `CUP_NAMES` or a
      `CupSpec`.
    * `image_size` (`int`, default `DEFAULT_IMAGE_SIZE`): side of the square camera frame, pixels.
    * `action_mode` (`str`, default `"discrete"`): one of `ACTION_MODES` (see Action Space).
    * `render_mode` (`str | None`, default `"rgb_array"`): `"rgb_array"` (`render()` returns the last
      frame) or None.
    * `sample_rate` (`int`, default `DEFAULT_SAMPLE_RATE`): the audio's sample rate, Hz.
    * `max_episode_steps` (`int | None`, default `None`): the truncation horizon; None takes the
      mode's default (see Action Space).
    * `target_fraction` (`float | None`, default `None`): the quantitative task's target, a fraction
      of the cup (only for that task).
    * `source` (`SourceSpec | None`, default `None`): the held container; None is `SourceSpec()`.
    * `config` (`PouringConfig | None`, default `None`): every other tunable (macro moves, speeds,
      start offsets, jitter, substeps); None is `PouringConfig()`.
    * `observe_pixels` (`bool`, default `True`): False skips rendering and `"pixels"` stays black
      (state- or audio-only runs, fast tests).
    * `scene` (`str | SceneVariation`, default `"none"`): what changes per episode, a name of
      `SCENE_PRESETS` or a `SceneVariation`.

    ```python
    >>> import gymnasium as gym
    >>> import ucmr_policy  # registers the envs
    >>> env = gym.make("ucmr_policy/PourWater-v0", action_mode="continuous", performer="human")
    >>> obs, info = env.reset(seed=0, options={"mode": "pour"})
    ```

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}

    def __init__(
        self,
        task: str = "water",
        performer: str = "robot",
        cup: str | CupSpec = DEFAULT_CUP,
        image_size: int = DEFAULT_IMAGE_SIZE,
        action_mode: str = "discrete",
        render_mode: str | None = "rgb_array",
        sample_rate: int = DEFAULT_SAMPLE_RATE,
        max_episode_steps: int | None = None,
        target_fraction: float | None = None,
        source: SourceSpec | None = None,
        config: PouringConfig | None = None,
        observe_pixels: bool = True,
        scene: str | SceneVariation = "none",
    ):
        self.task = resolve_task(task, target_fraction)
        self.material = MATERIALS[self.task.material]
        self.cup = resolve_cup(cup)
        self.source = source or SourceSpec()
        self.config = config or PouringConfig()
        self.scene = resolve_scene(scene)  # what may change per episode (lighting, colours, camera)
        self.scene_sample = SceneSample()
        self._check_arguments(performer, action_mode, render_mode, image_size, sample_rate, max_episode_steps)
        self.workspace = Workspace()
        self.default_performer = performer
        self.action_mode = action_mode
        self.render_mode = render_mode
        self.image_size = int(image_size)
        # Without pixels (state/audio-only RL, fast tests) the image observation stays black.
        self.observe_pixels = bool(observe_pixels)
        self.sample_rate = int(sample_rate)
        self.window_samples = window_samples(self.sample_rate)
        default_steps = CONTINUOUS_EPISODE_TICKS if action_mode == "continuous" else EPISODE_MACRO_STEPS
        self._max_episode_steps = max_episode_steps or default_steps
        self.max_episode_steps = self._max_episode_steps
        self.task_description = f"pour {self.material.name} into the cup"
        self._build_scene()
        self.synth = PouringSynth(AudioConfig(sample_rate=self.sample_rate), np.random.default_rng(0))
        self._make_spaces()
        self._max_tilt_speed_rad_s = math.radians(self.config.max_tilt_speed_deg_s)
        self._workspace_low = self.workspace.low.tolist()
        self._workspace_high = self.workspace.high.tolist()
        self._reset_state()

    def _build_scene(self) -> None:
        """The MuJoCo model with both performers, their IK solvers, and what visibility and contacts need."""
        self.model = mujoco.MjModel.from_xml_string(build_scene_xml(self.cup, self.source, self.image_size))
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
        self._scene_handles = SceneHandles.of(self.model, CAMERA_NAME)
        self._renderer: mujoco.Renderer | None = None
        self._scene_option = mujoco.MjvOption()
        self._scene_option.geomgroup[HIDDEN_GROUP] = 0
        self._black_frame = np.zeros((self.image_size, self.image_size, 3), np.uint8)

    def _make_spaces(self) -> None:
        size = self.image_size
        self.observation_space = spaces.Dict(
            {
                OBS_PIXELS: spaces.Box(0, 255, (size, size, 3), np.uint8),
                OBS_AUDIO: spaces.Box(-1.0, 1.0, (self.window_samples,), np.float32),
                OBS_AGENT_POS: spaces.Box(-2 * np.pi, 2 * np.pi, (STATE_DIM,), np.float32),
            }
        )
        if self.action_mode == "discrete":
            self.action_space = spaces.Discrete(N_MACRO_ACTIONS)
            self._action_low = self._action_high = []
            return
        if self.action_mode == "discrete_onehot":  # LeRobot passes (B, action_dim) float arrays
            self.action_space = spaces.Box(0.0, 1.0, (N_MACRO_ACTIONS,), np.float32)
        else:  # (dx, dy, dz, dtilt) as fractions of the maximum speeds
            self.action_space = spaces.Box(-1.0, 1.0, (CONTINUOUS_ACTION_DIM,), np.float32)
        self._action_low = self.action_space.low.tolist()
        self._action_high = self.action_space.high.tolist()

    def _check_arguments(self, performer, action_mode, render_mode, image_size, sample_rate, max_episode_steps):
        """One ValueError naming the first bad constructor argument, before anything is built."""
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
        if self.config.macro_duration_s < TICK_S:
            raise ValueError(f"config.macro_duration_s must be >= {TICK_S}")
        if max_episode_steps is not None and max_episode_steps <= 0:
            raise ValueError(f"max_episode_steps must be positive, got {max_episode_steps!r}")

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        self.performer = self.default_performer
        self.mode = "pour"
        self.target_ml = self.task.target_ml(self.cup)
        self.tool_pos = np.zeros(3)
        self.tool_tilt = 0.0
        self.steps = 0
        self.collided = False
        self._q_cmd = REST_QPOS[self.performer].copy()
        self.pour = self._new_pour(self.task.initial_ml, (0.0, 0.0, 0.0), 0.0)
        self._last_frame: np.ndarray | None = None
        self._window = np.zeros(self.window_samples, np.float32)
        self._label = label_from_flows(0.0, 0.0)

    def _new_pour(self, initial_ml: float, lip: tuple[float, float, float], tilt_rad: float) -> flow.Pour:
        return flow.Pour(self.source, self.material, self.cup, self.cup_center, TABLE_Z, initial_ml, lip, tilt_rad)

    @property
    def h(self) -> PerformerHandles:
        """Model indices of the active performer."""
        return self.handles[self.performer]

    @property
    def volumes(self) -> flow.Volumes:
        """Where the material is (ml): remaining in the source, in the cup, spilled."""
        return self.pour.volumes

    @property
    def stream(self) -> flow.StreamPath | None:
        """The last tick's stream (None when nothing left the source)."""
        return self.pour.stream

    @property
    def stream_flow_ml_s(self) -> float:
        """What left the source during the last tick (ml/s), wherever it landed."""
        return self.pour.outflow_ml_s

    @property
    def scene_option(self) -> mujoco.MjvOption:
        """The render options of the observed frame (the inactive performer's geoms hidden)."""
        return self._scene_option

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - set(RESET_OPTIONS) - set(IGNORED_RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; expected {', '.join(RESET_OPTIONS)}")
        self._reset_state()
        if not self.scene.is_identity:  # the default scene draws nothing: its episodes stay as they were
            self.scene_sample = self.scene.sample(self.np_random)
            self._scene_handles.apply(self.scene_sample)
        if "target_fraction" in options:
            self.task = resolve_task(self.task.name, options["target_fraction"])
            self.target_ml = self.task.target_ml(self.cup)
        self.performer = options.get("performer", self.default_performer)
        if self.performer not in PERFORMERS:
            raise ValueError(f"performer must be one of {PERFORMERS}, got {self.performer!r}")
        self.mode = options.get("mode", "pour")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        self._apply_visibility()
        ws = self.workspace
        state = options.get("start_state")
        if state is not None and not isinstance(state, PourState):
            raise ValueError(f"start_state must be a PourState, got {type(state).__name__}")
        if state is not None and self.mode != "pour":
            raise ValueError(f"start_state needs a pour episode, not mode={self.mode!r}")
        if state is None:
            macro = self.action_mode != "continuous" and self.mode == "pour"
            offset, tilt_deg = self.config.macro_start(self.material) if macro else (self.config.start_offset, 0.0)
            self.tool_pos = np.clip(self._start_position(options.get("start_pos"), offset), ws.low, ws.high)
            self.tool_tilt = math.radians(tilt_deg)
        else:
            self.tool_pos = np.clip(np.asarray(state.tool_pos, float), ws.low, ws.high)
            self.tool_tilt = min(max(float(state.tool_tilt_rad), ws.tilt_low), ws.tilt_high)
        elapsed = options.get("elapsed_steps", 0)
        if (
            isinstance(elapsed, bool)
            or not isinstance(elapsed, (int, np.integer))
            or not (0 <= elapsed < self._max_episode_steps)
        ):
            raise ValueError(f"elapsed_steps must be an int in [0, {self._max_episode_steps}), got {elapsed!r}")
        self.steps = int(elapsed)  # a start mid-pour (ACGD) has only the episode's remaining steps left
        self._place_performers()
        lip, _, tilt = self._lip_pose()
        initial_ml = self.task.initial_ml if self.mode == "pour" else 0.0  # empty-handed: nothing to pour
        self.pour = self._new_pour(initial_ml, lip, tilt)
        if state is not None:
            self.pour.set_volumes(state.remaining_ml, state.in_target_ml, state.spilled_ml, state.spill_moment)
        self.synth.reset(np.random.default_rng(self.np_random.integers(2**63)))
        self._render_frame()
        return self._observation(), self._info(np.zeros(self.chunk_samples, np.float32))

    def pour_state(self) -> PourState:
        """The container pose and volumes now (of the active performer)."""
        v = self.volumes
        return PourState(
            tool_pos=tuple(map(float, self.tool_pos)),
            tool_tilt_rad=float(self.tool_tilt),
            remaining_ml=float(v.remaining),
            in_target_ml=float(v.in_target),
            spilled_ml=float(v.spilled),
            spill_moment=tuple(map(float, self.pour.spill_moment)),
        )

    def snapshot(self) -> EnvSnapshot:
        """A copy of the whole state; `restore` of it continues exactly as this env would."""
        if self._last_frame is None:
            raise RuntimeError("call reset() before snapshot()")
        return EnvSnapshot(
            data=copy.copy(self.data),
            pour=copy.deepcopy(self.pour),
            synth=copy.deepcopy(self.synth),
            rng_state=copy.deepcopy(self.np_random.bit_generator.state),
            fields={k: copy.deepcopy(getattr(self, k)) for k in SNAPSHOT_FIELDS},
        )

    def restore(self, snapshot: EnvSnapshot) -> dict:
        """Continue from `snapshot` (of this env or one built with the same arguments); returns the
        observation at that moment. The snapshot is copied again, so it can be restored many times."""
        if not isinstance(snapshot, EnvSnapshot):
            raise ValueError(f"restore needs an EnvSnapshot, got {type(snapshot).__name__}")
        if snapshot.data.qpos.shape != self.data.qpos.shape or snapshot.fields["_last_frame"].shape != (
            self.image_size, self.image_size, 3,
        ):  # fmt: skip
            raise ValueError("the snapshot comes from an env with another scene or image size")
        if (snapshot.pour.cup, snapshot.pour.source, snapshot.pour.material) != (self.cup, self.source, self.material):
            raise ValueError("the snapshot comes from an env with another cup, container or material")
        self.data = copy.copy(snapshot.data)
        self.pour = copy.deepcopy(snapshot.pour)
        self.synth = copy.deepcopy(snapshot.synth)
        self.np_random.bit_generator.state = copy.deepcopy(snapshot.rng_state)
        for k, v in snapshot.fields.items():
            setattr(self, k, copy.deepcopy(v))
        if not self.scene.is_identity:
            self._scene_handles.apply(self.scene_sample)
        self._apply_visibility()
        return self._observation()

    def _start_position(self, start_pos, offset: tuple[float, float, float]) -> np.ndarray:
        """The commanded container position at reset: given, or jittered around `offset` from the rim."""
        if start_pos is not None:
            start = np.asarray(start_pos, dtype=float)
            if start.shape != (3,) or not np.all(np.isfinite(start)):
                raise ValueError(f"start_pos must be 3 finite numbers, got {start_pos!r}")
            return start
        rim = self.cup_center + [0.0, 0.0, self.cup.height_m]
        jitter = self.np_random.uniform(-1, 1, 3) * self.config.start_jitter_m
        return rim + np.asarray(offset) + jitter

    def _place_performers(self) -> None:
        """Park every performer at rest, then put the active one's container at the start pose."""
        mujoco.mj_resetData(self.model, self.data)
        for p in PERFORMERS:
            self.data.qpos[self.handles[p].qpos_adr] = REST_QPOS[p]
            self.data.ctrl[self.handles[p].actuator_ids] = REST_QPOS[p]
        q, err = self.ik[self.performer].solve(
            REST_QPOS[self.performer], self.tool_pos, tilt_quat(self.tool_tilt), iterations=START_IK_ITERATIONS
        )
        if err > START_REACH_TOLERANCE_M:
            raise ValueError(f"start_pos {self.tool_pos.tolist()} is out of the {self.performer}'s reach")
        self._q_cmd = q
        self.data.qpos[self.h.qpos_adr] = q
        self.data.ctrl[self.h.actuator_ids] = q
        grip = GRIPPER_CLOSED if self.mode == "pour" else GRIPPER_OPEN
        self.data.qpos[self.h.extra_qpos_adr] = grip
        self.data.ctrl[self.h.extra_actuator_ids] = grip
        mujoco.mj_forward(self.model, self.data)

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
    def _validate_action(self, action) -> int | list[float]:
        """A discrete action's index, or the continuous action as floats (clipped within a 1e-6 tolerance)."""
        if self.action_mode == "discrete":
            arr = np.asarray(action)
            if arr.size != 1 or not np.issubdtype(arr.dtype, np.number):
                raise ValueError(f"action must be one integer in [0, {N_MACRO_ACTIONS}), got {action!r}")
            value = float(arr.reshape(()))
            if not np.isfinite(value) or value != int(value) or not 0 <= value < N_MACRO_ACTIONS:
                raise ValueError(f"action must be one integer in [0, {N_MACRO_ACTIONS}), got {action!r}")
            return int(value)
        shape = self.action_space.shape
        arr = np.asarray(action, dtype=np.float64)
        if arr.shape != shape:
            raise ValueError(f"action must have shape {shape}, got {arr.shape}")
        values = arr.tolist()
        low, high = self._action_low, self._action_high
        # One pass on Python floats; NaN fails both comparisons, so it lands in the error branch.
        if not all(lo - 1e-6 <= v <= hi + 1e-6 for v, lo, hi in zip(values, low, high)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"action must be finite, got {values}")
            raise ValueError(f"action out of range [{min(low)}, {max(high)}]: {values}")
        if self.action_mode == "discrete_onehot":
            return int(np.argmax(arr))
        return [min(max(v, lo), hi) for v, lo, hi in zip(values, low, high)]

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
            dx, dy, dz, dtilt = act
            speed = self.config.max_speed_m_s
            x, y, z = self.tool_pos.tolist()
            pos = (x + dx * speed * TICK_S, y + dy * speed * TICK_S, z + dz * speed * TICK_S)
            plan = [(pos, self.tool_tilt + dtilt * self._max_tilt_speed_rad_s * TICK_S)]
        chunks = []
        for pos, tilt in plan:
            chunks.append(self._tick(pos, tilt))
            if self.collided:
                break
        self.steps += 1
        self._render_frame()
        info = self._info(self._fixed_length(chunks))
        terminated = bool(self.collided or (self.mode == "pour" and self.volumes.remaining <= 1e-9))
        truncated = bool(not terminated and self.steps >= self._max_episode_steps)
        if isinstance(act, int) and not (terminated or truncated):
            # A macro episode is judged when it ends; lerobot-eval counts an episode whose *any* step
            # says is_success, and a pause in the pour would otherwise count before an overflow.
            info["is_success"] = False
        reward = self.reward(info["is_success"], terminated or truncated)
        return self._observation(), reward, terminated, truncated, info

    @property
    def chunk_samples(self) -> int:
        """Length of `info["audio_chunk"]`: one action's ticks of audio (20 windows for a macro action).

        Fixed, so that vector envs can stack it: an action cut short by a collision is padded with
        silence, and reset returns silence (nothing was heard yet).
        """
        ticks = 1 if self.action_mode == "continuous" else int(round(self.config.macro_duration_s / TICK_S))
        return ticks * self.window_samples

    def _fixed_length(self, chunks: list[np.ndarray]) -> np.ndarray:
        audio = chunks[0] if len(chunks) == 1 else np.concatenate(chunks)
        missing = self.chunk_samples - len(audio)
        return audio if missing == 0 else np.concatenate([audio, np.zeros(missing, np.float32)])

    @staticmethod
    def reward(success: bool, episode_over: bool) -> float:
        """Sparse task reward: 1 for a step that ends the episode in success, else 0."""
        return 1.0 if success and episode_over else 0.0

    def _tick(self, pos, tilt: float) -> np.ndarray:
        """One 50 ms control tick to the commanded container pose (clipped to the workspace); returns its audio."""
        ws = self.workspace
        bounds = zip(pos, self._workspace_low, self._workspace_high)
        self.tool_pos = np.array([min(max(p, lo), hi) for p, lo, hi in bounds])
        self.tool_tilt = min(max(float(tilt), ws.tilt_low), ws.tilt_high)
        h = self.h
        q, _ = self.ik[self.performer].solve(
            self._q_cmd, self.tool_pos, tilt_quat(self.tool_tilt), iterations=self.config.ik_iterations
        )
        self._q_cmd = q
        self.data.ctrl[h.actuator_index] = q
        mujoco.mj_step(self.model, self.data, nstep=self.config.physics_substeps)
        if not np.isfinite(self.data.qpos).all():
            raise RuntimeError("simulation diverged (non-finite qpos); please report this as a bug")
        self.collided = self.collided or self._performer_touches_world()
        lip, direction, tilt_rad = self._lip_pose()
        in_target_before = self.volumes.in_target
        self.pour.advance(lip, direction, tilt_rad, TICK_S)
        return self._sound(in_target_before)

    def _performer_touches_world(self) -> bool:
        geoms = self._performer_geom_sets[self.performer]
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if (g1 in geoms and g2 in self._world_geoms) or (g2 in geoms and g1 in self._world_geoms):
                return True
        return False

    def _lip_pose(self) -> tuple[tuple[float, float, float], tuple[float, float], float]:
        """Lowest rim point of the held container, horizontal pour direction (x, y), and tilt angle.

        Nine matrix entries and a few scalars: Python floats, not numpy calls (this runs every tick).
        """
        d, h, src = self.data, self.h, self.source
        m00, _, m02, m10, _, m12, m20, _, m22 = d.site_xmat[h.center_site].tolist()
        cx, cy, cz = d.site_xpos[h.center_site].tolist()
        tilt = math.acos(min(max(m22, -1.0), 1.0))
        # -z projected on the rim plane (axis = third column) points from the axis to the lip.
        dx, dy, dz = m22 * m02, m22 * m12, -1.0 + m22 * m22
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        rx, ry, rz = (dx / norm, dy / norm, dz / norm) if norm > 1e-9 else (m00, m10, m20)
        half_height, rim_radius = src.height_m / 2, src.radius_m + src.wall_m
        lip = (
            cx + m02 * half_height + rx * rim_radius,
            cy + m12 * half_height + ry * rim_radius,
            cz + m22 * half_height + rz * rim_radius,
        )
        horizontal = math.hypot(rx, ry)
        direction = (rx / horizontal, ry / horizontal) if horizontal > 1e-9 else (0.0, 0.0)
        return lip, direction, tilt

    def _sound(self, in_target_before_ml: float) -> np.ndarray:
        """The tick's audio from what the pour did; keeps its last window and ground-truth label."""
        pour, cup = self.pour, self.cup
        qvel = self.data.qvel[self.h.dof_index]
        tick = TickAcoustics(
            duration_s=TICK_S,
            material=self.material.name,
            flow_in_ml_s=pour.flow_in_ml_s,
            flow_out_ml_s=pour.flow_out_ml_s,
            impact_speed_m_s=pour.impact_speed_m_s,
            air_column_start_m=air_column_m(in_target_before_ml, cup.radius_m, cup.height_m),
            air_column_end_m=air_column_m(pour.volumes.in_target, cup.radius_m, cup.height_m),
            cup_radius_m=cup.radius_m,
            joint_speed_rad_s=math.sqrt(qvel.dot(qvel)),
        )
        samples = self.synth.render(tick)
        self._window = samples[-self.window_samples :]
        self._label = label_from_flows(pour.flow_in_ml_s, pour.flow_out_ml_s)
        return samples

    # ------------------------------------------------------------------ observation
    def _render_frame(self) -> None:
        if not self.observe_pixels:
            self._last_frame = self._black_frame
            return
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.image_size, self.image_size)
        r = self._renderer
        r.update_scene(self.data, camera=CAMERA_NAME, scene_option=self._scene_option)
        draw_material(r.scene, self.material_view())
        self._last_frame = r.render()

    def material_view(self) -> MaterialView:
        pour = self.pour
        stream = pour.stream
        return MaterialView(
            rgba=np.array(self.material.rgba),
            cup_center=self.cup_center,
            cup_radius_m=self.cup.radius_m,
            cup_level_m=fill_height_m(pour.volumes.in_target, self.cup.radius_m),
            source_center=self.data.site_xpos[self.h.center_site].copy(),
            source_axis_mat=self.data.site_xmat[self.h.center_site].reshape(3, 3).copy(),
            source_radius_m=self.source.radius_m,
            source_height_m=self.source.height_m,
            source_volume_ml=pour.volumes.remaining,
            stream_points=stream.points if stream is not None else None,
            stream_radius_m=min(max(0.0015 + 0.0004 * math.sqrt(pour.outflow_ml_s), 0.0015), 0.006),
            puddle_center=pour.puddle_center,
            puddle_radius_m=pour.puddle_radius_m,
        )

    def _joint_obs(self) -> np.ndarray:
        h, qpos = self.h, self.data.qpos
        state = qpos[h.qpos_index].tolist()
        if len(state) < STATE_DIM:  # the UR5's 7th entry is the gripper opening
            state.append(sum(qpos[h.extra_qpos_adr].tolist()))
        return np.array(state + [0.0] * (STATE_DIM - len(state)), np.float32)

    def _observation(self) -> dict:
        return {
            OBS_PIXELS: self._last_frame.copy(),
            OBS_AUDIO: self._window.copy(),  # float32 and within [-1, 1]: the synthesiser's contract
            OBS_AGENT_POS: self._joint_obs(),
        }

    def _info(self, audio_chunk: np.ndarray) -> dict:
        pour = self.pour
        v = pour.volumes
        flowing = pour.outflow_ml_s >= FLOW_LABEL_THRESHOLD_ML_S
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
            "audio_label": int(self._label),  # physics ground truth: for evaluating labelers only
            "audio_label_name": LABEL_NAMES[self._label],
            "audio_chunk": audio_chunk,
            "is_success": bool(success),
            "collision": bool(self.collided),
            "tilt_deg": math.degrees(pour.tilt_rad),
            "lip_pos": pour.lip,
            "flow_ml_s": float(pour.outflow_ml_s),
            "performer": self.performer,
            "mode": self.mode,
        }

    def render(self):
        return None if self.render_mode is None else self._last_frame.copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
