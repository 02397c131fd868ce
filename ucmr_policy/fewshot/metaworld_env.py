"""MetaWorld (Farama v3) tasks as gymnasium envs for few-shot behaviour cloning (EC^2 appendix C, R3M's protocol).

    env = make_metaworld_env("drawer-open-v3", seed=0, image_size=64, camera="corner", horizon=150)
    obs, info = env.reset()                 # obs: {"pixels": (64, 64, 3) uint8, "agent_pos": (4,) float32}
    obs, _, _, truncated, info = env.step(env.expert_action())   # info["is_success"]: evaluation only

What the protocol fixes, and how this module follows it:
* Observation: one camera image and proprioception, the hand position and gripper opening (the
  first 4 entries of MetaWorld's 39-d state vector: `hand xyz, gripper` then object poses, the
  previous frame's 18 entries and the goal). A policy sees nothing else.
* Every reset draws fresh object and goal positions (MetaWorld freezes them by default:
  `_freeze_rand_vec`), from the env's seeded generator, so `reset(seed=s)` is reproducible.
* The 39-d state is goal-observable, like R3M's `-goal-observable` envs: MetaWorld's scripted
  experts (`metaworld.policies`) read the goal from it. It stays inside this module; demo
  generators call `env.expert_action()`.
* Success is `info["success"]` of MetaWorld (R3M scores the final step). `terminated` stays False;
  `truncated` comes at `horizon` steps (the paper's 500; CPU-scale runs use fewer).

Rendering is the CPU cost (MetaWorld's defaults took 0.1-0.25 s per frame here,
benchmarks/metaworld_speed.py), so frames come from a `mujoco.Renderer` of the env's own model at
the requested size with shadows, reflections, skybox (`scene.flags`) and multisampling
(`vis.quality.offsamples`) off. This changes the look: demos and rollouts must use the same
setting (`cheap_render`). Each env renders in its own GL context, made current on every render, so
several envs in one process do not draw into each other's buffers. The `corner*` cameras of
MetaWorld's scene have their up vector pointing down; their frames are flipped with `img[::-1]`,
as R3M does (upright; left and right stay mirrored, the same for every frame).

MuJoCo 4 shim: metaworld 3.1.1 pins mujoco 3.3.0, whose weld rows of `model.eq_data` have 11
entries (anchor 3, relative pose 3 + 4, torque scale 1). MuJoCo 4 appends a 12th, and metaworld's
`SawyerMocapBase.reset_mocap_welds` then fails to broadcast its 11 values. `apply_mujoco4_shim`
(called by every env here, idempotent) writes metaworld's own 11 values into `eq_data[i, :11]`;
it first checks that the first 11 entries still mean what they meant and that metaworld still
writes 11 values, and raises `MetaWorldShimError` otherwise.
"""

from __future__ import annotations

import types
import warnings
from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from ucmr_policy.constants import METAWORLD_FPS, METAWORLD_STATE_DIM, OBS_AGENT_POS, OBS_PIXELS

# One short instruction per task (the natural-language prompt of EC^2 and BC-Z). The first five are
# R3M's MetaWorld tasks; drawer-close, reach and door-open are further tasks whose experts work too.
METAWORLD_TASKS: dict[str, str] = {
    "assembly-v3": "put the ring on the peg",
    "bin-picking-v3": "move the block into the other bin",
    "button-press-topdown-v3": "press the button from the top",
    "drawer-open-v3": "open the drawer",
    "hammer-v3": "hammer the nail into the wall",
    "drawer-close-v3": "close the drawer",
    "reach-v3": "reach the goal position",
    "door-open-v3": "open the door",
}
# Tasks whose scripted expert succeeds on every one of 10 seeds within 100 steps (measured with
# this env at horizon 500: drawer-open first succeeds at steps 87-92, button-press-topdown at 59-75).
CPU_SCALE_TASKS = ("drawer-open-v3", "button-press-topdown-v3")
PAPER_HORIZON = 500  # EC^2 appendix C, R3M's env_constructor
CAMERAS = ("corner", "corner2", "corner3", "corner4", "topview", "behindGripper", "gripperPOV")
UPSIDE_DOWN_CAMERAS = frozenset({"corner", "corner2", "corner3", "corner4"})  # checked visually
DEFAULT_CAMERA = "corner"
PROPRIO_SLICE = slice(0, METAWORLD_STATE_DIM)  # hand xyz + gripper opening in the 39-d state
INSTALL_HINT = "pip install --no-deps metaworld==3.1.1 (the Makefile does this; see its comment)"

_SHIM_MARK = "_ucmr_mujoco4_shim"
_MUJOCO3_WELD_ENTRIES = 11  # anchor (3), relpose pos (3), relpose quat (4), torquescale (1)


class MetaWorldShimError(RuntimeError):
    """The installed metaworld or MuJoCo no longer matches what the MuJoCo 4 shim was written for."""


class MetaWorldEnvError(ValueError):
    """Bad arguments to the MetaWorld env; the message names every problem."""


def metaworld_installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("metaworld") is not None


def require_metaworld():
    """The `metaworld` module, or one ImportError that says how to install it."""
    try:
        import metaworld
    except ImportError as err:
        raise ImportError(f"the MetaWorld envs need the 'metaworld' package: {INSTALL_HINT}") from err
    return metaworld


def _weld_layout_problem() -> str | None:
    """None if the first 11 weld entries are anchor, relpose (pos, quat), torquescale as in MuJoCo 3."""
    xml = """<mujoco><worldbody><body name="a" mocap="true"/><body name="b"><freejoint/><geom size=".1"/></body>
      </worldbody><equality><weld body1="a" body2="b" anchor="1 2 3" relpose="4 5 6 0.5 0.5 0.5 0.5"
      torquescale="7"/></equality></mujoco>"""
    row = mujoco.MjModel.from_xml_string(xml).eq_data[0]
    want = np.array([1, 2, 3, 4, 5, 6, 0.5, 0.5, 0.5, 0.5, 7.0])
    if len(row) < _MUJOCO3_WELD_ENTRIES or not np.allclose(row[:_MUJOCO3_WELD_ENTRIES], want):
        return (
            f"MuJoCo {mujoco.__version__} weld eq_data row is {row.tolist()}, expected it to start with {want.tolist()}"
        )
    return None


def _metaworld_weld_values(original) -> np.ndarray:
    """What metaworld's own `reset_mocap_welds` writes into one MuJoCo-3-sized (11-entry) weld row."""
    model = types.SimpleNamespace(
        nmocap=1, eq_data=np.zeros((1, _MUJOCO3_WELD_ENTRIES)), eq_type=np.array([mujoco.mjtEq.mjEQ_WELD])
    )
    original(types.SimpleNamespace(model=model))
    return model.eq_data[0].copy()


def apply_mujoco4_shim() -> bool:
    """Make metaworld 3.1.1 run on MuJoCo 4 (module docstring); True if the shim is (now) in place.

    Returns False when MuJoCo's weld rows still have 11 entries (nothing to fix). Idempotent.
    """
    require_metaworld()
    from metaworld.sawyer_xyz_env import SawyerMocapBase

    original = getattr(SawyerMocapBase, "reset_mocap_welds", None)
    if original is None:
        raise MetaWorldShimError("metaworld.sawyer_xyz_env.SawyerMocapBase has no reset_mocap_welds any more")
    if getattr(original, _SHIM_MARK, False):
        return True
    if mujoco.mjNEQDATA == _MUJOCO3_WELD_ENTRIES:
        return False
    problem = _weld_layout_problem()
    if problem is None:
        try:
            values = _metaworld_weld_values(original)
        except Exception as err:  # its body changed: it no longer writes one 11-entry row per weld
            problem = f"metaworld's reset_mocap_welds no longer writes an 11-entry weld row ({err!r})"
    if problem is not None:
        raise MetaWorldShimError(
            f"the MuJoCo 4 shim for metaworld 3.1.1 does not fit the installed versions: {problem}. "
            f"Use metaworld 3.1.1 ({INSTALL_HINT}) or update ucmr_policy/fewshot/metaworld_env.py"
        )

    def reset_mocap_welds(self) -> None:
        """metaworld's weld reset, writing its 11 MuJoCo-3 values into the first 11 of MuJoCo 4's entries."""
        model = self.model
        if model.nmocap > 0 and model.eq_data is not None:
            for i in range(model.eq_data.shape[0]):
                if model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
                    model.eq_data[i, :_MUJOCO3_WELD_ENTRIES] = values

    reset_mocap_welds.__wrapped__ = original  # metaworld's own (for tests and inspection)
    setattr(reset_mocap_welds, _SHIM_MARK, True)
    SawyerMocapBase.reset_mocap_welds = reset_mocap_welds
    return True


def metaworld_sim(task: str, horizon: int, **metaworld_kwargs):
    """MetaWorld's own env of `task` (shimmed), goal-observable, fresh seeded positions each reset.

    `metaworld_kwargs` go to its constructor (render_mode, camera_name, width, height: its own
    rendering, which `MetaWorldEnv` does not use; the benchmark times it as the default setting).
    """
    apply_mujoco4_shim()
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    sim = ALL_V3_ENVIRONMENTS[task](**metaworld_kwargs)
    sim._partially_observable = False  # goal in the state, for the expert
    sim.__dict__.pop("sawyer_observation_space", None)  # cached bounds of the goal-hidden state
    sim._set_task_called = True  # no Task object: the positions are drawn per reset instead
    sim._freeze_rand_vec = False
    sim.seeded_rand_vec = True  # draw them from sim.np_random (seeded), not from np.random
    sim.max_path_length = horizon
    return sim


@dataclass
class MetaWorldEnvConfig:
    """One MetaWorld task as the few-shot BC env; every problem is named in one error."""

    task: str = CPU_SCALE_TASKS[0]
    image_size: int = 64
    camera: str = DEFAULT_CAMERA
    horizon: int = PAPER_HORIZON
    cheap_render: bool = True  # shadows, reflections, skybox and multisampling off (module docstring)
    observe_pixels: bool = True  # False: black frames, no rendering (state-only stepping)

    def __post_init__(self) -> None:
        problems = []
        if self.task not in METAWORLD_TASKS:
            problems.append(f"unknown MetaWorld task {self.task!r}: choose one of {sorted(METAWORLD_TASKS)}")
        if not isinstance(self.image_size, (int, np.integer)) or not 16 <= self.image_size <= 512:
            problems.append(f"image_size must be an int in [16, 512], got {self.image_size!r}")
        if self.camera not in CAMERAS:
            problems.append(f"camera must be one of {CAMERAS}, got {self.camera!r}")
        if not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            problems.append(f"horizon must be an int >= 1, got {self.horizon!r}")
        if problems:
            raise MetaWorldEnvError("invalid MetaWorld env config:\n  - " + "\n  - ".join(problems))


class MetaWorldEnv(gym.Env):
    """A MetaWorld task with image + proprioception observations, fresh positions each reset, an expert."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": METAWORLD_FPS}

    def __init__(self, config: MetaWorldEnvConfig | None = None, seed: int | None = None, **overrides):
        if config is not None and overrides:
            raise MetaWorldEnvError("give a MetaWorldEnvConfig or keyword arguments, not both")
        self.config = cfg = config or MetaWorldEnvConfig(**overrides)
        from metaworld.policies import ENV_POLICY_MAP

        self.sim = sim = metaworld_sim(cfg.task, cfg.horizon)  # its own renderer stays unused (docstring)
        self.task = cfg.task
        self.instruction = METAWORLD_TASKS[cfg.task]
        self.render_mode = "rgb_array"
        self._expert = ENV_POLICY_MAP[cfg.task]()
        self._camera_id = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_CAMERA, cfg.camera)
        if self._camera_id < 0:
            raise MetaWorldEnvError(f"{cfg.task} has no camera {cfg.camera!r}")
        self._flip = cfg.camera in UPSIDE_DOWN_CAMERAS
        self._renderer: mujoco.Renderer | None = None
        self._black = np.zeros((cfg.image_size, cfg.image_size, 3), np.uint8)
        proprio = sim.sawyer_observation_space
        self.observation_space = spaces.Dict(
            {
                OBS_PIXELS: spaces.Box(0, 255, (cfg.image_size, cfg.image_size, 3), np.uint8),
                OBS_AGENT_POS: spaces.Box(
                    proprio.low[PROPRIO_SLICE].astype(np.float32), proprio.high[PROPRIO_SLICE].astype(np.float32)
                ),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._initial_seed = seed
        self._state: np.ndarray | None = None
        self._frame = self._black
        self.steps = 0

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None and self._state is None:
            seed = self._initial_seed  # make_metaworld_env(seed=...) seeds the first reset
        super().reset(seed=seed)
        if seed is not None:
            self.sim.seed(seed)  # the object and goal positions come from sim.np_random
        self._state, _ = self.sim.reset()
        self.steps = 0
        self._render_frame()
        return self._observation(), {"is_success": False}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if self.steps >= self.config.horizon:
            raise RuntimeError(f"the episode ended at its horizon ({self.config.horizon} steps): call reset()")
        action = np.clip(np.asarray(action, np.float32).reshape(4), -1.0, 1.0)
        self._state, reward, _, _, sim_info = self.sim.step(action)
        self.steps += 1
        self._render_frame()
        info = dict(sim_info)
        info["is_success"] = bool(sim_info["success"])
        return self._observation(), float(reward), False, self.steps >= self.config.horizon, info

    def render(self) -> np.ndarray:
        return self._frame.copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.sim.close()

    # ------------------------------------------------------------------ for demo generators and tests
    @property
    def state(self) -> np.ndarray:
        """MetaWorld's 39-d (goal-observable) state: what the scripted expert reads, never a policy input."""
        if self._state is None:
            raise RuntimeError("call reset() first")
        return self._state.copy()

    def expert_action(self) -> np.ndarray:
        """The scripted expert's action (`metaworld.policies`) for the current state, float32 in [-1, 1]."""
        with warnings.catch_warnings():  # its P-controllers warn whenever they saturate
            warnings.simplefilter("ignore", UserWarning)
            action = self._expert.get_action(self.state)
        return np.clip(np.asarray(action, np.float32), -1.0, 1.0)

    def hand_position(self) -> np.ndarray:
        """The simulator's hand body position (what `agent_pos[:3]` reports)."""
        return self.sim.data.body("hand").xpos.copy()

    # ------------------------------------------------------------------ internals
    def _observation(self) -> dict:
        return {
            OBS_PIXELS: self._frame.copy(),
            OBS_AGENT_POS: self._state[PROPRIO_SLICE].astype(np.float32),
        }

    def _render_frame(self) -> None:
        if not self.config.observe_pixels:
            self._frame = self._black
            return
        if self._renderer is None:
            self._renderer = self._make_renderer()
        self._renderer.update_scene(self.sim.data, camera=self._camera_id)
        frame = self._renderer.render()  # makes this env's GL context current first
        self._frame = np.ascontiguousarray(frame[::-1]) if self._flip else frame

    def _make_renderer(self) -> mujoco.Renderer:
        size = self.config.image_size
        model = self.sim.model
        if self.config.cheap_render:
            model.vis.quality.offsamples = 0  # read when the GL context is made: before the Renderer
        renderer = mujoco.Renderer(model, size, size)
        if self.config.cheap_render:
            for flag in (
                mujoco.mjtRndFlag.mjRND_SHADOW,
                mujoco.mjtRndFlag.mjRND_REFLECTION,
                mujoco.mjtRndFlag.mjRND_SKYBOX,
            ):
                renderer.scene.flags[flag] = 0
        return renderer


def make_metaworld_env(
    task: str = CPU_SCALE_TASKS[0],
    seed: int | None = None,
    image_size: int = 64,
    camera: str = DEFAULT_CAMERA,
    horizon: int = PAPER_HORIZON,
    cheap_render: bool = True,
    observe_pixels: bool = True,
) -> MetaWorldEnv:
    """The few-shot BC env of one MetaWorld task (see the module docstring); `seed` seeds the first reset."""
    config = MetaWorldEnvConfig(
        task=task,
        image_size=image_size,
        camera=camera,
        horizon=horizon,
        cheap_render=cheap_render,
        observe_pixels=observe_pixels,
    )
    return MetaWorldEnv(config, seed=seed)
