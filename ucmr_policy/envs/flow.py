"""Reduced-order pouring: how much leaves a tilted container, and where the stream lands.

Thousands of particles would cost seconds per simulated second on a CPU and are not
deterministic enough for +-5 ml pours (see docs/simulation.md). Instead:

* Retention. A container tilted by theta can hold V_cap(theta): the interior below the horizontal
  plane through its lowest rim point (the lip). Water surfaces stay horizontal; a granular
  surface avalanches only beyond its angle of repose phi, so sand keeps V_cap(theta - phi).
* Outflow. Liquid above the lip leaves over a weir: Q = 2/3 C_d b sqrt(2g) h^1.5 with the head
  h = excess / A_surface (theta). Sand leaves at a nearly head-independent Beverloo rate.
  Both laws are integrated in closed form over a control tick, so a tick costs microseconds.
* Stream. The outflow leaves the lip ballistically; where it crosses the target rim plane decides
  in-cup or spilled. The cup overflows into `spilled`.

Bookkeeping is exact: remaining + in_target + spilled == initial after every tick.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ucmr_policy.envs.specs import CupSpec, MaterialSpec, SourceSpec
from ucmr_policy.physics import GRAVITY, ML_PER_M3

_THETA_GRID = np.radians(np.linspace(0.0, 180.0, 721))  # 0.25 deg resolution
STREAM_RADIUS_M = 0.003  # half-width of the falling stream; it must clear the rim by this


@lru_cache(maxsize=16)
def retention_tables(radius_m: float, height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """V_cap(theta) [ml] and free-surface area at the lip A(theta) [m^2] of a cylinder.

    The interior is sampled on an (x, u) grid (x across the tilt direction, u along the axis),
    each cell weighted by its chord length, so one table serves every tilt including > 90 deg.
    """
    nx, nu = 160, 200
    x = (np.arange(nx) + 0.5) / nx * 2 * radius_m - radius_m
    u = (np.arange(nu) + 0.5) / nu * height_m
    chord = 2 * np.sqrt(np.maximum(radius_m**2 - x**2, 0.0))
    cell_volume = chord[:, None] * (2 * radius_m / nx) * (height_m / nu) * np.ones((1, nu))
    # Rescale so the grid volume equals the exact cylinder volume.
    cell_volume *= np.pi * radius_m**2 * height_m / cell_volume.sum()
    xs, us = np.meshgrid(x, u, indexing="ij")
    band = 0.002  # a 2 mm band above the lip gives the free-surface area there
    v_cap = np.empty_like(_THETA_GRID)
    area = np.empty_like(_THETA_GRID)
    for i in range(0, len(_THETA_GRID), 64):  # chunks keep the temporaries small
        theta = _THETA_GRID[i : i + 64]
        s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
        # World height of each cell relative to the lip (x = +R, u = H); the lip side goes down.
        rel = -(xs - radius_m) * s + (us - height_m) * c
        v_cap[i : i + 64] = ((rel <= 0.0) * cell_volume).sum(axis=(1, 2)) * ML_PER_M3
        area[i : i + 64] = (((rel > 0.0) & (rel <= band)) * cell_volume).sum(axis=(1, 2)) / band
    return v_cap, np.maximum(area, 1e-6)


def _interp_theta(table: np.ndarray, theta: float) -> float:
    return float(np.interp(np.clip(theta, 0.0, np.pi), _THETA_GRID, table))


def retained_capacity_ml(source: SourceSpec, material: MaterialSpec, tilt_rad: float) -> float:
    """What the tilted source can hold without pouring (granular: minus the repose angle)."""
    v_cap, _ = retention_tables(source.radius_m, source.height_m)
    return _interp_theta(v_cap, effective_tilt(material, tilt_rad))


def effective_tilt(material: MaterialSpec, tilt_rad: float) -> float:
    """Tilt of the material's surface relative to the container's cross-section."""
    return max(tilt_rad - np.radians(material.repose_angle_deg), 0.0)


def outflow_ml(
    source: SourceSpec, material: MaterialSpec, volume_ml: float, tilt_rad: float, dt: float
) -> tuple[float, float]:
    """Volume that leaves during `dt` at a fixed tilt, and the head above the lip at the start.

    Weir: dE/dt = -k (E/A)^1.5  =>  E(t) = (E0^-0.5 + k A^-1.5 t / 2)^-2 (exact).
    Granular: dE/dt = -Q0 min(1, E/E_r) (linear, then exponential over the last ml).
    """
    v_cap_table, area_table = retention_tables(source.radius_m, source.height_m)
    theta = effective_tilt(material, tilt_rad)
    excess_ml = volume_ml - _interp_theta(v_cap_table, theta)
    if excess_ml <= 0.0 or volume_ml <= 0.0:
        return 0.0, 0.0
    area = _interp_theta(area_table, theta)
    excess = excess_ml / ML_PER_M3
    head = excess / area
    if material.granular:
        rate = material.granular_rate_ml_s
        ramp_ml = 1.0
        linear_ml = max(excess_ml - ramp_ml, 0.0)
        t_linear = linear_ml / rate
        if dt <= t_linear:
            out = rate * dt
        else:
            rest = excess_ml - linear_ml
            out = linear_ml + rest * (1.0 - np.exp(-(dt - t_linear) * rate / ramp_ml))
        return float(min(out, volume_ml)), float(head)
    k = 2.0 / 3.0 * material.discharge_coefficient * source.lip_width_m * np.sqrt(2 * GRAVITY)
    remaining = (excess**-0.5 + 0.5 * k * area**-1.5 * dt) ** -2
    return float(min((excess - remaining) * ML_PER_M3, volume_ml)), float(head)


def exit_speed_m_s(material: MaterialSpec, head_m: float) -> float:
    """Horizontal speed with which the stream leaves the lip."""
    if material.granular:
        return 0.15  # grains slide off the lip slowly
    return float(np.sqrt(2 * GRAVITY * max(head_m, 0.0)))


@dataclass(frozen=True)
class StreamPath:
    """The falling stream from the lip, sampled for drawing, with where it lands."""

    points: np.ndarray  # (n, 3) world points from the lip to the landing point
    rim_point: np.ndarray  # where it crosses the target's rim plane (or the lip, if below it)
    lands_in_cup: bool
    impact_speed_m_s: float


def stream_path(
    lip: np.ndarray,
    velocity: np.ndarray,
    cup_center: np.ndarray,
    cup: CupSpec,
    liquid_level_m: float,
    table_z: float,
    n_points: int = 5,
) -> StreamPath:
    """Ballistic path p(t) = lip + v t - g t^2 / 2 z, and its fate at the target rim plane."""
    rim_z = cup_center[2] + cup.height_m
    vz = velocity[2]

    def time_to_height(z: float) -> float:
        dz = lip[2] - z
        if dz <= 0:
            return 0.0
        return float((vz + np.sqrt(vz**2 + 2 * GRAVITY * dz)) / GRAVITY)

    def at(t: float) -> np.ndarray:
        return lip + velocity * t - np.array([0.0, 0.0, 0.5 * GRAVITY * t**2])

    t_rim = time_to_height(rim_z)
    p_rim = at(t_rim)
    radial = float(np.hypot(p_rim[0] - cup_center[0], p_rim[1] - cup_center[1]))
    inside = radial <= cup.radius_m - STREAM_RADIUS_M
    if lip[2] < rim_z:  # lip already below the rim: it is inside the cup or beside it
        p_rim = lip
        radial = float(np.hypot(lip[0] - cup_center[0], lip[1] - cup_center[1]))
        inside = radial <= cup.radius_m - STREAM_RADIUS_M
    floor_z = cup_center[2] + liquid_level_m if inside else table_z
    t_land = max(time_to_height(floor_z), 1e-4)
    ts = np.linspace(0.0, t_land, n_points)
    points = lip[None, :] + velocity[None, :] * ts[:, None]
    points[:, 2] -= 0.5 * GRAVITY * ts**2
    v_land = velocity - np.array([0.0, 0.0, GRAVITY * t_land])
    return StreamPath(points, p_rim, bool(inside), float(np.linalg.norm(v_land)))


@dataclass
class Volumes:
    """Where the material is, in ml. Kept as three independent accumulators (tested to sum)."""

    initial: float
    remaining: float
    in_target: float = 0.0
    spilled: float = 0.0

    def transfer(self, amount_ml: float, into_cup: bool, cup_capacity_ml: float) -> tuple[float, float]:
        """Move `amount_ml` out of the source; returns (into cup, onto table)."""
        amount = min(max(amount_ml, 0.0), self.remaining)
        self.remaining -= amount
        if not into_cup:
            self.spilled += amount
            return 0.0, amount
        room = max(cup_capacity_ml - self.in_target, 0.0)
        kept = min(amount, room)
        self.in_target += kept
        self.spilled += amount - kept  # overflow runs down the outside of the cup
        return kept, amount - kept
