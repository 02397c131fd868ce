"""Drawing what the physics model knows but MuJoCo does not: liquid levels, stream, puddle.

The material is not a MuJoCo body (see flow.py), so it is added to the abstract scene after
`update_scene`, each frame, as a few primitive geoms. Images therefore show how full each
container is and where the stream goes, which is what the encoder must learn to see.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ucmr_policy.physics import fill_height_m


@dataclass
class MaterialView:
    """Everything the overlay needs for one frame (world coordinates, metres)."""

    rgba: np.ndarray
    cup_center: np.ndarray  # inner bottom centre of the target cup
    cup_radius_m: float
    cup_level_m: float
    source_center: np.ndarray
    source_axis_mat: np.ndarray  # (3, 3) container orientation
    source_radius_m: float
    source_height_m: float
    source_volume_ml: float
    stream_points: np.ndarray | None  # (n, 3) or None when nothing flows
    stream_radius_m: float
    puddle_center: np.ndarray | None
    puddle_radius_m: float


def _add_geom(scene: mujoco.MjvScene, geom_type: int, size, pos, mat, rgba) -> mujoco.MjvGeom | None:
    if scene.ngeom >= scene.maxgeom:
        return None
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(
        geom,
        geom_type,
        np.asarray(size, dtype=float),
        np.asarray(pos, dtype=float),
        np.asarray(mat, dtype=float).ravel(),
        np.asarray(rgba, dtype=np.float32),
    )
    geom.category = mujoco.mjtCatBit.mjCAT_DECOR
    scene.ngeom += 1
    return geom


_IDENTITY = np.eye(3)


def _add_segment_box(scene: mujoco.MjvScene, start: np.ndarray, end: np.ndarray, half_width: float, rgba) -> None:
    """A box of square section 2 x half_width from `start` to `end` (its local z along the segment)."""
    axis = end - start
    length = float(np.linalg.norm(axis))
    if length < 1e-9:
        return
    quat, mat = np.zeros(4), np.zeros(9)
    mujoco.mju_quatZ2Vec(quat, axis / length)
    mujoco.mju_quat2Mat(mat, quat)
    _add_geom(scene, mujoco.mjtGeom.mjGEOM_BOX, [half_width, half_width, length / 2], (start + end) / 2, mat, rgba)


def draw_material(scene: mujoco.MjvScene, view: MaterialView) -> None:
    cyl = mujoco.mjtGeom.mjGEOM_CYLINDER
    if view.cup_level_m > 5e-4:
        half = view.cup_level_m / 2
        _add_geom(
            scene,
            cyl,
            [view.cup_radius_m * 0.97, half, 0],
            view.cup_center + [0, 0, half + 0.002],
            _IDENTITY,
            view.rgba,
        )
    if view.source_volume_ml > 0.5:
        # Drawn along the axis at the upright fill height: a cue for "how much is left".
        h = min(fill_height_m(view.source_volume_ml, view.source_radius_m), view.source_height_m)
        axis = view.source_axis_mat[:, 2]
        bottom = view.source_center - axis * view.source_height_m / 2
        # Opaque (a transparent one costs ~0.4 ms a frame); it shows as a darker band through the
        # see-through container.
        _add_geom(
            scene, cyl, [view.source_radius_m * 0.95, h / 2, 0], bottom + axis * h / 2, view.source_axis_mat, view.rgba
        )
    if view.stream_points is not None:
        pts = view.stream_points
        # Square-section box segments: the stream is 1-2 px wide at 96 px, and llvmpipe draws a box
        # (12 triangles) in ~35 us against ~90 us for a tessellated cylinder and ~0.2 ms for a capsule.
        for a, b in zip(pts[:-1], pts[1:]):
            _add_segment_box(scene, a, b, view.stream_radius_m, view.rgba)
    if view.puddle_center is not None and view.puddle_radius_m > 1e-3:
        _add_geom(
            scene, cyl, [view.puddle_radius_m, 0.0015, 0], view.puddle_center + [0, 0, 0.0015], _IDENTITY, view.rgba
        )
