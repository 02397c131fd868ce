"""The MJCF scene: table, target cup, a UR5 (CB3) built from its DH table, a human arm, camera.

Both performers live in one model so switching performer at reset needs no new model or GL
context: the inactive one is moved to a hidden geom group and loses its collisions.
Geometry is capsules, cylinders and boxes only (a 96 px frame renders in milliseconds on llvmpipe).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ucmr_policy.envs.specs import CupSpec, SourceSpec

# UR5 (CB3) Denavit-Hartenberg parameters (Universal Robots), metres and radians.
UR5_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
UR5_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
UR5_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
UR5_MASSES = (3.7, 8.393, 2.275, 1.219, 1.219, 0.1879)  # kg, per link (UR5 URDF)
UR5_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
UR5_LIMIT = 2 * np.pi  # every UR5 joint turns +-360 deg; the elbow is kept within +-pi
HUMAN_JOINTS = ("sh_flex", "sh_abd", "sh_rot", "elbow_flex", "pronation", "wrist_flex", "wrist_dev")
HUMAN_UPPER_ARM_M, HUMAN_FOREARM_M, HUMAN_HAND_M = 0.29, 0.26, 0.08  # adult proportions

TABLE_Z = 0.0  # table top; everything stands on it
CUP_POS = np.array([0.55, 0.0, TABLE_Z])  # target cup centre (bottom of the inside)
ROBOT_BASE = np.array([0.38, 0.44, TABLE_Z])
HUMAN_SHOULDER = np.array([0.34, 0.42, 0.34])
MIC_POS = np.array([0.62, -0.18, 0.12])
CAMERA_POS = np.array([0.47, -0.42, 0.27])
CAMERA_TARGET = np.array([0.47, 0.1, 0.11])
TOOL_LENGTH_M = 0.115  # flange to container axis
HIDDEN_GROUP = 5  # geoms of the inactive performer / put-away container are drawn in no view
CAMERA_NAME = "main"  # the one camera: what the env observes

# contype/conaffinity: performer parts (2/1) touch only the world (1/2), never each other.
PERFORMER_COLLISION = 'contype="2" conaffinity="1"'
WORLD_COLLISION = 'contype="1" conaffinity="2"'

# Rotation taking flange axes to container axes: the flange approaches along -y (robot behind
# the scene), its x axis is the container axis, so wrist 3 tilts the container about world y.
CONTAINER_IN_FLANGE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# The hand holds the container from behind, fingers forward (-y), the container on its +x side.
CONTAINER_IN_HAND = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _fmt(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.ravel(v))


def _mat_to_quat(mat: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, dtype=float).ravel())
    return quat


def _axis_quat(axis: str, angle: float) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.eye(3)["xyz".index(axis)], angle)
    return quat


def look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    forward = (target - pos) / np.linalg.norm(target - pos)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.concatenate([right, up])


def _stave_ring(n: int, radius: float, height: float, wall: float, z_center: float, attrs: str) -> str:
    """An open cylinder as n box staves (MuJoCo has no hollow primitive)."""
    half_width = radius * np.tan(np.pi / n) + wall / 2
    staves = []
    for i in range(n):
        ang = 2 * np.pi * i / n
        x, y = (radius + wall / 2) * np.cos(ang), (radius + wall / 2) * np.sin(ang)
        staves.append(
            f'<geom type="box" size="{wall / 2:.4f} {half_width:.4f} {height / 2:.4f}" '
            f'pos="{x:.5f} {y:.5f} {z_center:.4f}" euler="0 0 {ang:.5f}" {attrs}/>'
        )
    return "".join(staves)


def _container_xml(prefix: str, source: SourceSpec, pos: np.ndarray, quat: np.ndarray) -> str:
    """Source container: closed bottom, 12 wall staves, a lip site at the +x rim."""
    r, h, w = source.radius_m, source.height_m, source.wall_m
    # Staves collide but are not drawn; one see-through cylinder is drawn instead (13 transparent
    # geoms cost llvmpipe ~1 ms a frame, one costs a tenth of that).
    staves = _stave_ring(12, r, h, w, 0.0, f'group="{HIDDEN_GROUP}" rgba="0 0 0 0" {PERFORMER_COLLISION} mass="0.02"')
    staves += (
        f'<geom type="cylinder" size="{r + w:.4f} {h / 2:.4f}" material="{prefix}_mat" '
        'contype="0" conaffinity="0" mass="0"/>'
    )
    return f"""
      <body name="{prefix}_container" pos="{_fmt(pos)}" quat="{_fmt(quat)}">
        <geom name="{prefix}_bottom" type="cylinder" size="{r + w:.4f} {w / 2:.4f}"
              pos="0 0 {-h / 2 - w / 2:.4f}" material="{prefix}_mat" {PERFORMER_COLLISION}
              mass="0.05"/>
        {staves}
        <site name="{prefix}_center" pos="0 0 0" size="0.004" rgba="0 0 0 0"/>
        <site name="{prefix}_lip" pos="{r + w:.4f} 0 {h / 2:.4f}" size="0.004" rgba="0 0 0 0"/>
      </body>"""


def _ur5_xml(source: SourceSpec) -> str:
    """Six DH links; each child sits at Trans_z(d) Trans_x(a) Rot_x(alpha) of its parent."""
    radii = (0.06, 0.054, 0.045, 0.04, 0.04, 0.035)
    bodies_open, bodies_close = [], []
    for i in range(6):
        child = np.array([UR5_A[i], 0.0, UR5_D[i]])
        limit = np.pi if UR5_JOINTS[i] == "elbow" else UR5_LIMIT
        # The shoulder column stands on the table: it cannot hit it, so it does not collide.
        collision = PERFORMER_COLLISION if i > 0 else 'contype="0" conaffinity="0"'
        seg = (
            f'<geom type="capsule" fromto="0 0 0 {_fmt(child)}" size="{radii[i]:.3f}" '
            f'material="ur_grey" {collision} mass="0"/>'
            if np.linalg.norm(child) > 1e-6
            else ""
        )
        joint_cap = (
            f'<geom type="cylinder" size="{radii[i] * 1.05:.3f} {radii[i] * 1.1:.3f}" '
            f'material="ur_blue" {collision} mass="0"/>'
        )
        bodies_open.append(f"""
    <body name="ur5_link{i + 1}" {'pos="0 0 0"' if i == 0 else ""} gravcomp="1">
      <joint name="{UR5_JOINTS[i]}" axis="0 0 1" range="{-limit:.5f} {limit:.5f}"
             armature="0.1" damping="2"/>
      <inertial pos="{_fmt(child / 2)}" mass="{UR5_MASSES[i]}"
                diaginertia="{_fmt(np.full(3, 0.01 + UR5_MASSES[i] * (np.linalg.norm(child) ** 2) / 12))}"/>
      {joint_cap}{seg}""")
        nxt = _axis_quat("x", UR5_ALPHA[i])
        bodies_open.append(f'<frame pos="{_fmt(child)}" quat="{_fmt(nxt)}">')
        bodies_close.append("</frame></body>")
    fl = source.radius_m + source.wall_m + 0.012  # finger offset from the container axis
    gripper = f"""
      <body name="ur5_gripper" gravcomp="1">
        <geom name="ur5_palm" type="box" size="0.03 0.05 0.02" pos="-0.02 0 0.02" material="ur_dark"
              {PERFORMER_COLLISION} mass="0.4"/>
        <body name="ur5_finger_l" pos="0 0 0.04" gravcomp="1">
          <joint name="finger_l" type="slide" axis="0 1 0" range="0 0.03" armature="0.01"/>
          <geom type="box" size="0.012 0.006 0.05" pos="-0.03 {fl:.4f} 0.05" material="ur_dark"
                {PERFORMER_COLLISION} mass="0.05"/>
        </body>
        <body name="ur5_finger_r" pos="0 0 0.04" gravcomp="1">
          <joint name="finger_r" type="slide" axis="0 -1 0" range="0 0.03" armature="0.01"/>
          <geom type="box" size="0.012 0.006 0.05" pos="-0.03 {-fl:.4f} 0.05" material="ur_dark"
                {PERFORMER_COLLISION} mass="0.05"/>
        </body>
        <site name="ur5_tcp" pos="0 0 {TOOL_LENGTH_M}" quat="{_fmt(_mat_to_quat(CONTAINER_IN_FLANGE))}"
              size="0.004" rgba="0 0 0 0"/>
        {_container_xml("ur5", source, np.array([0, 0, TOOL_LENGTH_M]), _mat_to_quat(CONTAINER_IN_FLANGE))}
      </body>"""
    return f"""
  <body name="ur5_base" pos="{_fmt(ROBOT_BASE)}">
    <geom type="cylinder" size="0.075 0.02" pos="0 0 0.02" material="ur_grey" contype="0"
          conaffinity="0"/>
    {"".join(bodies_open)}{gripper}{"".join(reversed(bodies_close))}
  </body>"""


def _human_xml(source: SourceSpec) -> str:
    """Shoulder-elbow-wrist arm, 7 DoF, a static torso and head so the image shows a person."""
    ua, fa, hand = HUMAN_UPPER_ARM_M, HUMAN_FOREARM_M, HUMAN_HAND_M
    j = HUMAN_JOINTS
    grasp = np.array([0.0, 0.05, -hand * 0.6])  # container axis in front of the palm
    torso = HUMAN_SHOULDER + np.array([0.16, 0.14, -0.2])
    return f"""
  <body name="human_torso" pos="{_fmt(torso)}">
    <geom name="human_torso_geom" type="capsule" size="0.13 0.2" euler="0 0 0" material="sleeve"
          contype="0" conaffinity="0"/>
    <geom name="human_head" type="sphere" size="0.09" pos="0 0.02 0.4" material="skin"
          contype="0" conaffinity="0"/>
  </body>
  <body name="human_shoulder" pos="{_fmt(HUMAN_SHOULDER)}" gravcomp="1">
    <joint name="{j[0]}" axis="1 0 0" range="-3.0 1.2" armature="0.05" damping="2"/>
    <joint name="{j[1]}" axis="0 1 0" range="-1.5 1.5" armature="0.05" damping="2"/>
    <joint name="{j[2]}" axis="0 0 1" range="-1.6 1.6" armature="0.05" damping="2"/>
    <inertial pos="0 0 {-ua / 2}" mass="2.0" diaginertia="0.015 0.015 0.003"/>
    <geom type="capsule" fromto="0 0 0 0 0 {-ua}" size="0.05" material="sleeve"
          {PERFORMER_COLLISION} mass="0"/>
    <body name="human_forearm" pos="0 0 {-ua}" gravcomp="1">
      <joint name="{j[3]}" axis="1 0 0" range="-2.6 0.05" armature="0.03" damping="1"/>
      <joint name="{j[4]}" axis="0 0 1" range="-1.6 1.6" armature="0.02" damping="1"/>
      <inertial pos="0 0 {-fa / 2}" mass="1.3" diaginertia="0.008 0.008 0.001"/>
      <geom type="capsule" fromto="0 0 0 0 0 {-fa * 0.75}" size="0.04" material="sleeve"
            {PERFORMER_COLLISION} mass="0"/>
      <geom type="capsule" fromto="0 0 {-fa * 0.75} 0 0 {-fa}" size="0.033" material="skin"
            {PERFORMER_COLLISION} mass="0"/>
      <body name="human_hand" pos="0 0 {-fa}" gravcomp="1">
        <joint name="{j[5]}" axis="1 0 0" range="-1.2 1.2" armature="0.01" damping="0.5"/>
        <joint name="{j[6]}" axis="0 1 0" range="-0.6 0.6" armature="0.01" damping="0.5"/>
        <inertial pos="0 0 {-hand / 2}" mass="0.45" diaginertia="0.001 0.001 0.0005"/>
        <geom name="human_palm" type="box" size="0.042 0.014 {hand / 2}" pos="0 0 {-hand / 2}"
              material="skin" {PERFORMER_COLLISION} mass="0"/>
        <geom name="human_thumb" type="capsule" fromto="0.035 -0.01 -0.02 0.04 -0.05 -0.05"
              size="0.011" material="skin" {PERFORMER_COLLISION} mass="0"/>
        <site name="human_tcp" pos="{_fmt(grasp)}" quat="{_fmt(_mat_to_quat(CONTAINER_IN_HAND))}"
              size="0.004" rgba="0 0 0 0"/>
        {_container_xml("human", source, grasp, _mat_to_quat(CONTAINER_IN_HAND))}
      </body>
    </body>
  </body>"""


def _cup_xml(cup: CupSpec) -> str:
    """Target cup: 16 textured staves and a bottom for the eye, one solid cylinder for contacts."""
    r, h, w = cup.radius_m, cup.height_m, cup.wall_m
    staves = _stave_ring(16, r, h, w, h / 2, 'material="cup_mat" contype="0" conaffinity="0"')
    return f"""
  <body name="target_cup" pos="{_fmt(CUP_POS)}">
    <geom name="target_cup_collider" type="cylinder" size="{r + w:.4f} {h / 2:.4f}"
          pos="0 0 {h / 2:.4f}" rgba="0 0 0 0" group="{HIDDEN_GROUP}" {WORLD_COLLISION}/>
    <geom type="cylinder" size="{r + w:.4f} 0.002" pos="0 0 0.002" material="cup_mat"
          contype="0" conaffinity="0"/>
    {staves}
  </body>"""


def _cup_texture_xml(cup: CupSpec) -> str:
    rgb1 = _fmt(cup.rgba[:3])
    if cup.texture == "flat":
        return f'<material name="cup_mat" rgba="{_fmt(cup.rgba)}" specular="0.2"/>'
    builtin = "checker" if cup.texture == "checker" else "gradient"
    mark = "" if cup.texture == "checker" else 'mark="edge" markrgb="1 1 1"'
    return (
        f'<texture name="cup_tex" type="2d" builtin="{builtin}" rgb1="{rgb1}" '
        f'rgb2="{_fmt(cup.texture_rgb2)}" width="64" height="64" {mark}/>'
        f'<material name="cup_mat" texture="cup_tex" texrepeat="1 4" specular="0.2"/>'
    )


def build_scene_xml(cup: CupSpec, source: SourceSpec, image_size: int) -> str:
    xyaxes = look_at_xyaxes(CAMERA_POS, CAMERA_TARGET)
    return f"""
<mujoco model="ucmr_pouring">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal"/>
  <size memory="8M"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="{max(image_size, 640)}" offheight="{max(image_size, 640)}"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="table_tex" type="2d" builtin="checker" rgb1="0.55 0.45 0.35"
             rgb2="0.5 0.4 0.3" width="128" height="128"/>
    <material name="table_mat" texture="table_tex" texrepeat="6 4"/>
    <material name="ur_grey" rgba="0.72 0.74 0.76 1"/>
    <material name="ur_blue" rgba="0.25 0.45 0.7 1"/>
    <material name="ur_dark" rgba="0.15 0.15 0.17 1"/>
    <material name="skin" rgba="0.87 0.68 0.56 1"/>
    <material name="sleeve" rgba="0.2 0.55 0.45 1"/>
    <material name="ur5_mat" rgba="{_fmt(source.rgba)}" specular="0.3"/>
    <material name="human_mat" rgba="{_fmt(source.rgba)}" specular="0.3"/>
    {_cup_texture_xml(cup)}
  </asset>
  <worldbody>
    <light pos="0.4 -0.3 1.5" dir="0 0.2 -1" castshadow="false" diffuse="0.5 0.5 0.5"/>
    <geom name="table" type="box" size="0.6 0.45 0.02" pos="0.45 0.05 {TABLE_Z - 0.02}"
          material="table_mat" {WORLD_COLLISION}/>
    <geom name="wall" type="box" size="1.5 0.01 0.8" pos="0.45 0.95 0.3" rgba="0.8 0.82 0.85 1"
          contype="0" conaffinity="0"/>
    <camera name="{CAMERA_NAME}" pos="{_fmt(CAMERA_POS)}" xyaxes="{_fmt(xyaxes)}" fovy="52"/>
    <site name="microphone" pos="{_fmt(MIC_POS)}" size="0.01" rgba="0.1 0.1 0.1 1"/>
    {_cup_xml(cup)}
    {_ur5_xml(source)}
    {_human_xml(source)}
  </worldbody>
  <actuator>
    {
        "".join(
            f'<position name="act_{n}" joint="{n}" kp="{kp}" kv="{kv}" ctrlrange="{-lim:.5f} {lim:.5f}"/>'
            for n, kp, kv, lim in zip(
                UR5_JOINTS,
                (2000, 2000, 1500, 500, 500, 500),
                (200, 200, 150, 50, 50, 50),
                (UR5_LIMIT, UR5_LIMIT, np.pi, UR5_LIMIT, UR5_LIMIT, UR5_LIMIT),
            )
        )
    }
    <position name="act_finger_l" joint="finger_l" kp="200" kv="10" ctrlrange="0 0.03"/>
    <position name="act_finger_r" joint="finger_r" kp="200" kv="10" ctrlrange="0 0.03"/>
    {
        "".join(
            f'<position name="act_{n}" joint="{n}" kp="{kp}" kv="{kv}"/>'
            for n, kp, kv in zip(HUMAN_JOINTS, (400, 400, 300, 300, 100, 80, 80), (40, 40, 30, 30, 10, 8, 8))
        )
    }
  </actuator>
</mujoco>"""


@dataclass
class PerformerHandles:
    """Indices into the model for one performer (robot or human)."""

    name: str
    qpos_adr: np.ndarray  # arm joints (IK acts on these)
    dof_adr: np.ndarray
    actuator_ids: np.ndarray
    joint_ranges: np.ndarray  # (n, 2)
    tcp_site: int  # where the container axis is when holding one
    center_site: int
    lip_site: int
    geom_ids: np.ndarray  # every geom of this performer (arm, hand, container)
    container_geom_ids: np.ndarray
    extra_qpos_adr: np.ndarray  # gripper fingers (robot only)
    extra_actuator_ids: np.ndarray
    # qpos_adr, dof_adr and actuator_ids as slices where contiguous: indexing with them is cheaper.
    qpos_index: slice | np.ndarray
    dof_index: slice | np.ndarray
    actuator_index: slice | np.ndarray


def _index(addresses: np.ndarray) -> slice | np.ndarray:
    """A slice for contiguous ascending addresses (a view, and cheaper to index with), else the array."""
    if addresses.size and np.array_equal(addresses, np.arange(addresses[0], addresses[0] + addresses.size)):
        return slice(int(addresses[0]), int(addresses[0]) + addresses.size)
    return addresses


def _subtree_bodies(model: mujoco.MjModel, root: int) -> list[int]:
    return [b for b in range(model.nbody) if _is_descendant(model, b, root)]


def _is_descendant(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body != 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return root == 0


def performer_handles(model: mujoco.MjModel, name: str) -> PerformerHandles:
    joints = UR5_JOINTS if name == "robot" else HUMAN_JOINTS
    prefix = "ur5" if name == "robot" else "human"
    root = "ur5_base" if name == "robot" else "human_shoulder"
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints]
    aids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"act_{j}") for j in joints]
    bodies = set(_subtree_bodies(model, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, root)))
    container = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{prefix}_container")
    if name == "human":
        bodies |= {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "human_torso")}
    geoms = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in bodies]
    finger_names = ("finger_l", "finger_r") if name == "robot" else ()
    fj = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in finger_names]
    fa = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"act_{j}") for j in finger_names]
    site = lambda s: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s)  # noqa: E731
    qpos_adr = np.array([model.jnt_qposadr[j] for j in jids])
    dof_adr = np.array([model.jnt_dofadr[j] for j in jids])
    actuator_ids = np.array(aids)
    return PerformerHandles(
        name=name,
        qpos_adr=qpos_adr,
        dof_adr=dof_adr,
        actuator_ids=actuator_ids,
        joint_ranges=np.array([model.jnt_range[j] for j in jids]),
        tcp_site=site(f"{prefix}_tcp"),
        center_site=site(f"{prefix}_center"),
        lip_site=site(f"{prefix}_lip"),
        geom_ids=np.array(geoms),
        container_geom_ids=np.array([g for g in geoms if int(model.geom_bodyid[g]) == container]),
        extra_qpos_adr=np.array([model.jnt_qposadr[j] for j in fj], dtype=int),
        extra_actuator_ids=np.array(fa, dtype=int),
        qpos_index=_index(qpos_adr),
        dof_index=_index(dof_adr),
        actuator_index=_index(actuator_ids),
    )
