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

`Pour` applies these laws to one episode, a tick at a time, from the lip's pose. Bookkeeping is
exact: remaining + in_target + spilled == initial after every tick.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ucmr_policy.envs.specs import CupSpec, MaterialSpec, SourceSpec
from ucmr_policy.physics import GRAVITY, ML_PER_M3, fill_height_m

_THETA_GRID = np.radians(np.linspace(0.0, 180.0, 721))  # 0.25 deg resolution
STREAM_RADIUS_M = 0.003  # half-width of the falling stream; it must clear the rim by this
OVERFLOW_OFFSET_M = 0.02  # a cup's overflow lands this far outside its rim
PUDDLE_DEPTH_M = 0.003  # spilled material spreads this deep on the table ...
PUDDLE_MAX_RADIUS_M = 0.12  # ... up to this radius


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


@lru_cache(maxsize=16)
def _retention_lists(radius_m: float, height_m: float) -> tuple[list[float], list[float]]:
    """`retention_tables` as Python lists: a per-tick lookup is then a bisect, not numpy calls."""
    v_cap, area = retention_tables(radius_m, height_m)
    return v_cap.tolist(), area.tolist()


_THETA_LIST = _THETA_GRID.tolist()


def _interp_theta(table: list[float], theta: float) -> float:
    """`np.interp(clip(theta, 0, pi), _THETA_GRID, table)`, the same arithmetic on Python floats."""
    theta = min(max(theta, 0.0), math.pi)
    j = bisect.bisect_right(_THETA_LIST, theta) - 1
    if j >= len(_THETA_LIST) - 1 or _THETA_LIST[j] == theta:
        return table[j]
    slope = (table[j + 1] - table[j]) / (_THETA_LIST[j + 1] - _THETA_LIST[j])
    return slope * (theta - _THETA_LIST[j]) + table[j]


def retained_capacity_ml(source: SourceSpec, material: MaterialSpec, tilt_rad: float) -> float:
    """What the tilted source can hold without pouring (granular: minus the repose angle)."""
    v_cap, _ = _retention_lists(source.radius_m, source.height_m)
    return _interp_theta(v_cap, effective_tilt(material, tilt_rad))


def effective_tilt(material: MaterialSpec, tilt_rad: float) -> float:
    """Tilt of the material's surface relative to the container's cross-section."""
    return max(tilt_rad - math.radians(material.repose_angle_deg), 0.0)


def outflow_ml(
    source: SourceSpec, material: MaterialSpec, volume_ml: float, tilt_rad: float, dt: float
) -> tuple[float, float]:
    """Volume that leaves during `dt` at a fixed tilt, and the head above the lip at the start.

    Weir: dE/dt = -k (E/A)^1.5  =>  E(t) = (E0^-0.5 + k A^-1.5 t / 2)^-2 (exact).
    Granular: dE/dt = -Q0 min(1, E/E_r) (linear, then exponential over the last ml).
    """
    v_cap_table, area_table = _retention_lists(source.radius_m, source.height_m)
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
            out = linear_ml + rest * (1.0 - float(np.exp(-(dt - t_linear) * rate / ramp_ml)))
        return float(min(out, volume_ml)), float(head)
    k = 2.0 / 3.0 * material.discharge_coefficient * source.lip_width_m * math.sqrt(2 * GRAVITY)
    remaining = (excess**-0.5 + 0.5 * k * area**-1.5 * dt) ** -2
    return float(min((excess - remaining) * ML_PER_M3, volume_ml)), float(head)


def exit_speed_m_s(material: MaterialSpec, head_m: float) -> float:
    """Horizontal speed with which the stream leaves the lip."""
    if material.granular:
        return 0.15  # grains slide off the lip slowly
    return math.sqrt(2 * GRAVITY * max(head_m, 0.0))


@dataclass(frozen=True)
class StreamPath:
    """The falling stream from the lip, sampled for drawing, with where it lands."""

    points: np.ndarray  # (n, 3) world points from the lip to the landing point
    rim_point: np.ndarray  # where it crosses the target's rim plane (or the lip, if below it)
    lands_in_cup: bool
    impact_speed_m_s: float


def stream_path(
    lip: Sequence[float],
    velocity: Sequence[float],
    cup_center: Sequence[float],
    cup: CupSpec,
    liquid_level_m: float,
    table_z: float,
    n_points: int = 5,
) -> StreamPath:
    """Ballistic path p(t) = lip + v t - g t^2 / 2 z, and its fate at the target rim plane.

    Three-vectors are a dozen scalars: the arithmetic runs on Python floats (a tick calls this
    once, and numpy's per-call cost would dominate).
    """
    lx, ly, lz = map(float, lip)
    vx, vy, vz = map(float, velocity)
    cx, cy, cz = map(float, cup_center)
    rim_z = cz + cup.height_m

    def time_to_height(z: float) -> float:
        dz = lz - z
        if dz <= 0:
            return 0.0
        return (vz + math.sqrt(vz**2 + 2 * GRAVITY * dz)) / GRAVITY

    if lz < rim_z:  # lip already below the rim: it is inside the cup or beside it
        rim_point = (lx, ly, lz)
    else:
        t_rim = time_to_height(rim_z)
        rim_point = (lx + vx * t_rim, ly + vy * t_rim, lz + vz * t_rim - 0.5 * GRAVITY * t_rim**2)
    inside = math.hypot(rim_point[0] - cx, rim_point[1] - cy) <= cup.radius_m - STREAM_RADIUS_M
    floor_z = cz + liquid_level_m if inside else table_z
    t_land = max(time_to_height(floor_z), 1e-4)
    step = t_land / (n_points - 1)
    times = [k * step for k in range(n_points - 1)] + [t_land]
    half_g = 0.5 * GRAVITY
    points = np.array([(lx + vx * t, ly + vy * t, lz + vz * t - half_g * (t * t)) for t in times])
    impact_speed = math.hypot(vx, vy, vz - GRAVITY * t_land)
    return StreamPath(points, np.array(rim_point), inside, impact_speed)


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


class Pour:
    """One episode's material: where it is, what the last tick's stream did, where spills collect.

    The env moves the container and calls `advance` once per tick with the lip's pose; the
    renderer, the acoustics, the demonstrators and the env's `info` read the results here. An
    empty-handed (wave) episode starts with nothing in the source, so nothing ever flows. Poses
    are (x, y, z) floats: a tick's arithmetic is a few dozen scalars.
    """

    def __init__(
        self,
        source: SourceSpec,
        material: MaterialSpec,
        cup: CupSpec,
        cup_center: Sequence[float],
        table_z: float,
        initial_ml: float,
        lip: Sequence[float],
        tilt_rad: float,
    ):
        self.source, self.material, self.cup = source, material, cup
        self.cup_center = tuple(map(float, cup_center))
        self.table_z = table_z
        self.volumes = Volumes(initial_ml, initial_ml)
        self._lip = tuple(map(float, lip))  # lowest rim point of the source, at the last tick's end
        self.tilt_rad = float(tilt_rad)
        self.stream: StreamPath | None = None  # the last tick's stream, None when nothing left the source
        self.outflow_ml_s = 0.0  # what left the source during the last tick, wherever it landed
        self.flow_in_ml_s = 0.0  # ... of which landed in the cup
        self.flow_out_ml_s = 0.0  # ... and on the table (including the cup's overflow)
        self.impact_speed_m_s = 0.0
        self._spill_moment = np.zeros(3)  # sum of spilled ml x where they landed

    @property
    def lip(self) -> np.ndarray:
        return np.array(self._lip)

    @property
    def spill_moment(self) -> np.ndarray:
        return self._spill_moment.copy()

    def set_volumes(self, remaining_ml: float, in_target_ml: float, spilled_ml: float, spill_moment=(0.0, 0.0, 0.0)):
        """Start mid-pour: the material split as given (it must add up to the initial volume)."""
        parts = (remaining_ml, in_target_ml, spilled_ml)
        if min(parts) < 0 or abs(sum(parts) - self.volumes.initial) > 1e-6 * max(1.0, self.volumes.initial):
            raise ValueError(f"volumes {parts} ml must be >= 0 and add up to the initial {self.volumes.initial} ml")
        self.volumes = Volumes(self.volumes.initial, float(remaining_ml), float(in_target_ml), float(spilled_ml))
        self._spill_moment = np.asarray(spill_moment, dtype=float).copy()

    def advance(self, lip: tuple[float, float, float], direction: tuple[float, float], tilt_rad: float, dt: float):
        """One tick at the lip's new pose: what leaves the source, where it lands, the volumes.

        `direction` is the horizontal unit vector (x, y) the lip points along: the stream leaves that way.
        """
        (x0, y0, z0), (x1, y1, z1) = self._lip, lip
        self._lip, self.tilt_rad = lip, tilt_rad
        volumes, cup = self.volumes, self.cup
        out_ml, head = outflow_ml(self.source, self.material, volumes.remaining, tilt_rad, dt)
        self.stream = None
        kept = spilled = impact = 0.0
        if out_ml > 0.0:
            exit_speed = exit_speed_m_s(self.material, head)
            velocity = (
                (x1 - x0) / dt + direction[0] * exit_speed,
                (y1 - y0) / dt + direction[1] * exit_speed,
                (z1 - z0) / dt,
            )
            level = fill_height_m(volumes.in_target, cup.radius_m)
            self.stream = stream_path(lip, velocity, self.cup_center, cup, level, self.table_z)
            kept, spilled = volumes.transfer(out_ml, self.stream.lands_in_cup, cup.capacity_ml)
            impact = self.stream.impact_speed_m_s
            if spilled > 0:
                # A miss lands where the stream ends; an overflow runs down the cup's far side.
                if self.stream.lands_in_cup:
                    landing = np.array(self.cup_center) + [cup.radius_m + OVERFLOW_OFFSET_M, 0, 0]
                else:
                    landing = self.stream.points[-1]
                self._spill_moment += spilled * landing
        self.outflow_ml_s = out_ml / dt
        self.flow_in_ml_s, self.flow_out_ml_s = kept / dt, spilled / dt
        self.impact_speed_m_s = impact

    @property
    def puddle_center(self) -> np.ndarray | None:
        """Mean landing point of everything spilled (None before the first spill)."""
        spilled = self.volumes.spilled
        return self._spill_moment / spilled if spilled > 0 else None

    @property
    def puddle_radius_m(self) -> float:
        """Radius of the spilled volume spread PUDDLE_DEPTH_M deep, at most PUDDLE_MAX_RADIUS_M."""
        spilled = self.volumes.spilled
        radius = math.sqrt(spilled / ML_PER_M3 / (math.pi * PUDDLE_DEPTH_M)) if spilled > 0 else 0.0
        return min(radius, PUDDLE_MAX_RADIUS_M)
