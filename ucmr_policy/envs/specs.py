"""Named cups, source containers and tasks: the data that configures a pouring scene.

Everything that says "how big" or "how much" lives here and is validated once, so a bad size or
an unknown name fails with one ValueError naming the field instead of deep inside MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ucmr_policy.constants import CUP_NAMES, DEFAULT_CUP, MATERIAL_NAMES, TASK_NAMES
from ucmr_policy.physics import cylinder_capacity_ml


def _require_positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{owner}.{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class CupSpec:
    """The target cup: an open cylinder standing on the table."""

    name: str
    radius_m: float  # inner radius a (also the acoustic end-correction radius)
    height_m: float  # inner height H (rim above the inner bottom)
    wall_m: float = 0.004
    rgba: tuple[float, float, float, float] = (0.9, 0.9, 0.92, 1.0)
    texture: str = "flat"  # "flat" | "checker" | "stripes": cups must differ in texture too
    texture_rgb2: tuple[float, float, float] = (0.5, 0.5, 0.5)

    def __post_init__(self) -> None:
        _require_positive(f"cup[{self.name}]", radius_m=self.radius_m, height_m=self.height_m, wall_m=self.wall_m)
        if self.texture not in ("flat", "checker", "stripes"):
            raise ValueError(f"cup[{self.name}].texture must be flat|checker|stripes, got {self.texture!r}")

    @property
    def capacity_ml(self) -> float:
        return cylinder_capacity_ml(self.radius_m, self.height_m)


@dataclass(frozen=True)
class SourceSpec:
    """The container the performer holds and pours from (a straight-walled cup or kettle)."""

    name: str = "kettle"
    radius_m: float = 0.035
    height_m: float = 0.12
    wall_m: float = 0.004
    lip_width_m: float = 0.025  # effective weir width of the pouring lip / spout
    rgba: tuple[float, float, float, float] = (0.75, 0.2, 0.15, 0.55)  # see-through: show the level

    def __post_init__(self) -> None:
        _require_positive(
            f"source[{self.name}]",
            radius_m=self.radius_m,
            height_m=self.height_m,
            wall_m=self.wall_m,
            lip_width_m=self.lip_width_m,
        )

    @property
    def capacity_ml(self) -> float:
        return cylinder_capacity_ml(self.radius_m, self.height_m)


# The paper's target cup (DEFAULT_CUP) holds 200 ml (§4.4) with a 3.5 cm radius; the other two are
# for the generalization experiment (train on one cup, test on two others, Table II).
CUPS: dict[str, CupSpec] = {
    DEFAULT_CUP: CupSpec(DEFAULT_CUP, 0.035, 200e-6 / (np.pi * 0.035**2), rgba=(0.92, 0.92, 0.94, 1.0), texture="flat"),
    "blue_tall": CupSpec(
        "blue_tall", 0.030, 0.075, rgba=(0.2, 0.35, 0.85, 1.0), texture="stripes", texture_rgb2=(0.9, 0.9, 0.95)
    ),
    "green_wide": CupSpec(
        "green_wide", 0.042, 0.042, rgba=(0.2, 0.7, 0.3, 1.0), texture="checker", texture_rgb2=(0.1, 0.35, 0.15)
    ),
}


@dataclass(frozen=True)
class MaterialSpec:
    """How a material leaves a tilted container (see envs/flow.py for the laws)."""

    name: str
    repose_angle_deg: float = 0.0  # 0 for liquids: the surface stays horizontal
    discharge_coefficient: float = 0.62  # weir C_d (liquids)
    granular_rate_ml_s: float = 0.0  # Beverloo-type constant rate (granular materials)
    rgba: tuple[float, float, float, float] = (0.25, 0.5, 0.95, 1.0)  # opaque: cheaper to draw

    @property
    def granular(self) -> bool:
        return self.granular_rate_ml_s > 0


MATERIALS: dict[str, MaterialSpec] = {
    "water": MaterialSpec("water"),
    # Dry sand: angle of repose 30-35 deg, outflow nearly independent of head (Beverloo).
    "sand": MaterialSpec("sand", repose_angle_deg=33.0, granular_rate_ml_s=25.0, rgba=(0.86, 0.74, 0.48, 1.0)),
}


@dataclass(frozen=True)
class TaskSpec:
    """What counts as success. Volumes in ml; the quantitative task's target is a cup fraction."""

    name: str
    material: str
    initial_ml: float = 300.0
    min_fill_fraction: float | None = 0.4  # water/sand: at least this fraction of the cup
    target_fraction: float | None = None  # quantitative: pour exactly this fraction ...
    tolerance_ml: float = 5.0  # ... within +-5 ml (paper §4.4)
    spill_tolerance_ml: float = 5.0  # every task: at most this much on the table
    quantitative: bool = False
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.material not in MATERIALS:
            raise ValueError(f"task.material must be one of {sorted(MATERIALS)}, got {self.material!r}")
        _require_positive(
            f"task[{self.name}]",
            initial_ml=self.initial_ml,
            tolerance_ml=self.tolerance_ml,
            spill_tolerance_ml=self.spill_tolerance_ml,
        )

    def target_ml(self, cup: CupSpec) -> float:
        """The volume the task asks for in this cup (the minimum for non-quantitative tasks)."""
        if self.quantitative:
            return float(self.target_fraction * cup.capacity_ml)
        return float(self.min_fill_fraction * cup.capacity_ml)

    def is_success(self, in_target_ml: float, spilled_ml: float, cup: CupSpec) -> bool:
        if spilled_ml > self.spill_tolerance_ml:
            return False
        if self.quantitative:
            return abs(in_target_ml - self.target_ml(cup)) <= self.tolerance_ml
        return in_target_ml >= self.target_ml(cup)


TASKS: dict[str, TaskSpec] = {
    "water": TaskSpec("water", "water"),
    "quantitative": TaskSpec("quantitative", "water", min_fill_fraction=None, target_fraction=0.5, quantitative=True),
    "sand": TaskSpec("sand", "sand"),
}


def _check_names(kind: str, table: dict, names: tuple[str, ...]) -> None:
    """The tables here must define exactly the names `constants.py` promises to every consumer."""
    if tuple(table) != names:
        raise RuntimeError(f"specs.{kind} defines {tuple(table)}, constants.py names {names}")


_check_names("CUPS", CUPS, CUP_NAMES)
_check_names("MATERIALS", MATERIALS, MATERIAL_NAMES)
_check_names("TASKS", TASKS, TASK_NAMES)


def resolve_cup(cup: str | CupSpec) -> CupSpec:
    if isinstance(cup, CupSpec):
        return cup
    if cup not in CUPS:
        raise ValueError(f"cup must be one of {sorted(CUPS)} or a CupSpec, got {cup!r}")
    return CUPS[cup]


def resolve_task(task: str, target_fraction: float | None = None) -> TaskSpec:
    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    spec = TASKS[task]
    if target_fraction is not None:
        if not spec.quantitative:
            raise ValueError(f"target_fraction is only for the quantitative task, not {task!r}")
        if not (0 < target_fraction <= 1):
            raise ValueError(f"target_fraction must be in (0, 1], got {target_fraction!r}")
        spec = TaskSpec(**{**spec.__dict__, "target_fraction": float(target_fraction)})
    return spec
