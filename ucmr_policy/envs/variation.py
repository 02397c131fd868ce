"""Scene variation: lighting, table and wall colours, camera pose, drawn per episode.

The paper credits UCMR with ignoring "the texture of the cup, change of illumination"; the default
scene never changes, so it cannot tell. Protocol: a `SceneVariation` (a named preset or your own)
says what may change and by how much; `PouringEnv(scene=...)` draws a `SceneSample` from it at every
reset (from the env's seeded generator, so a seed gives the same scene) and writes it into the MuJoCo
model's light, material, geom and camera fields (no model rebuild). The identity preset "none" draws
nothing, so default episodes are what they were. Presets "train" and "test" are disjoint: the test
lighting lies outside the train range, its table and wall colours are others, its camera moves more.
Cups are a constructor argument of the env (Table II's generalization test uses the other two).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

Interval = tuple[float, float]
RGB = tuple[float, float, float]
NOMINAL_TABLE_RGB: RGB = (1.0, 1.0, 1.0)  # the table material's tint over its checker texture
NOMINAL_WALL_RGB: RGB = (0.8, 0.82, 0.85)


@dataclass(frozen=True)
class SceneSample:
    """One episode's scene: what `apply` writes into the model."""

    light_scale: float = 1.0
    light_tint: RGB = (1.0, 1.0, 1.0)
    table_rgb: RGB = NOMINAL_TABLE_RGB
    wall_rgb: RGB = NOMINAL_WALL_RGB
    camera_shift_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    camera_turn_deg: tuple[float, float] = (0.0, 0.0)  # yaw (about world z), pitch (about the camera x)


@dataclass(frozen=True)
class SceneVariation:
    light_scale: tuple[Interval, ...] = ((1.0, 1.0),)  # one interval drawn uniformly, then a value in it
    light_tint: float = 0.0  # per-channel factor in 1 +- this
    table_rgb: tuple[RGB, ...] = (NOMINAL_TABLE_RGB,)  # palettes: one colour drawn per episode
    wall_rgb: tuple[RGB, ...] = (NOMINAL_WALL_RGB,)
    camera_shift_m: float = 0.0  # each axis uniform in +- this
    camera_turn_deg: float = 0.0  # yaw and pitch uniform in +- this

    def problems(self) -> list[str]:
        out = []
        if not self.light_scale or any(not 0 < lo <= hi for lo, hi in self.light_scale):
            out.append(f"light_scale must be intervals 0 < lo <= hi, got {self.light_scale}")
        if not 0 <= self.light_tint < 1:
            out.append(f"light_tint must be in [0, 1), got {self.light_tint}")
        for name in ("table_rgb", "wall_rgb"):
            palette = getattr(self, name)
            if not palette or any(len(c) != 3 or not all(0 <= x <= 1 for x in c) for c in palette):
                out.append(f"{name} must be a non-empty list of RGB triples in [0, 1], got {palette}")
        if self.camera_shift_m < 0 or self.camera_turn_deg < 0:
            out.append("camera_shift_m and camera_turn_deg must be >= 0")
        return out

    @property
    def is_identity(self) -> bool:
        return self == SceneVariation()

    def sample(self, rng: np.random.Generator) -> SceneSample:
        lo, hi = self.light_scale[int(rng.integers(len(self.light_scale)))]
        tint = 1.0 + rng.uniform(-self.light_tint, self.light_tint, 3)
        return SceneSample(
            light_scale=float(rng.uniform(lo, hi)),
            light_tint=tuple(map(float, tint)),
            table_rgb=tuple(self.table_rgb[int(rng.integers(len(self.table_rgb)))]),
            wall_rgb=tuple(self.wall_rgb[int(rng.integers(len(self.wall_rgb)))]),
            camera_shift_m=tuple(map(float, rng.uniform(-self.camera_shift_m, self.camera_shift_m, 3))),
            camera_turn_deg=tuple(map(float, rng.uniform(-self.camera_turn_deg, self.camera_turn_deg, 2))),
        )


SCENE_PRESETS = {
    "none": SceneVariation(),
    "train": SceneVariation(
        light_scale=((0.75, 1.25),),
        light_tint=0.08,
        table_rgb=((1.0, 1.0, 1.0), (0.8, 0.9, 1.0), (1.0, 0.85, 0.7)),
        wall_rgb=((0.8, 0.82, 0.85), (0.9, 0.88, 0.78), (0.72, 0.8, 0.74)),
        camera_shift_m=0.015,
        camera_turn_deg=2.0,
    ),
    "test": SceneVariation(
        light_scale=((0.5, 0.7), (1.3, 1.5)),
        light_tint=0.15,
        table_rgb=((0.55, 0.7, 1.0), (0.6, 1.0, 0.6)),
        wall_rgb=((0.95, 0.78, 0.78), (0.68, 0.72, 0.95)),
        camera_shift_m=0.03,
        camera_turn_deg=4.0,
    ),
}


def resolve_scene(scene: str | SceneVariation) -> SceneVariation:
    if isinstance(scene, SceneVariation):
        problems = scene.problems()
        if problems:
            raise ValueError("invalid SceneVariation: " + "; ".join(problems))
        return scene
    if scene not in SCENE_PRESETS:
        raise ValueError(f"scene must be one of {sorted(SCENE_PRESETS)} or a SceneVariation, got {scene!r}")
    return SCENE_PRESETS[scene]


@dataclass
class SceneHandles:
    """The model fields a sample writes, and their values as built (what a sample scales / moves)."""

    model: mujoco.MjModel
    camera: int
    table_material: int
    wall: int
    nominal: dict = field(default_factory=dict)

    @classmethod
    def of(cls, model: mujoco.MjModel, camera_name: str) -> SceneHandles:
        h = cls(
            model,
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name),
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, "table_mat"),
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "wall"),
        )
        h.nominal = {
            "light_diffuse": model.light_diffuse.copy(),
            "light_ambient": model.light_ambient.copy(),
            "head_diffuse": model.vis.headlight.diffuse.copy(),
            "head_ambient": model.vis.headlight.ambient.copy(),
            "cam_pos": model.cam_pos[h.camera].copy(),
            "cam_quat": model.cam_quat[h.camera].copy(),
        }
        return h

    def apply(self, s: SceneSample) -> None:
        m, n = self.model, self.nominal
        gain = s.light_scale * np.asarray(s.light_tint)
        m.light_diffuse[:] = np.clip(n["light_diffuse"] * gain, 0, 1)
        m.light_ambient[:] = np.clip(n["light_ambient"] * gain, 0, 1)
        m.vis.headlight.diffuse[:] = np.clip(n["head_diffuse"] * gain, 0, 1)
        m.vis.headlight.ambient[:] = np.clip(n["head_ambient"] * gain, 0, 1)
        m.mat_rgba[self.table_material, :3] = s.table_rgb
        m.geom_rgba[self.wall, :3] = s.wall_rgb
        m.cam_pos[self.camera] = n["cam_pos"] + np.asarray(s.camera_shift_m)
        yaw, pitch = np.radians(s.camera_turn_deg)
        turn_z, turn_x, quat = np.zeros(4), np.zeros(4), np.zeros(4)
        mujoco.mju_axisAngle2Quat(turn_z, np.array([0.0, 0.0, 1.0]), yaw)
        mujoco.mju_axisAngle2Quat(turn_x, np.array([1.0, 0.0, 0.0]), pitch)
        mujoco.mju_mulQuat(quat, turn_z, n["cam_quat"])  # yaw in the world frame
        mujoco.mju_mulQuat(quat, quat.copy(), turn_x)  # pitch about the camera's own x axis
        m.cam_quat[self.camera] = quat
