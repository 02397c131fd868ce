"""Physical quantities shared by the simulator, the audio, the labeler, rewards and tests.

One place for each: the flow model, the acoustics and the tests all call these functions, so a
change of constant or law changes every consumer at once.
"""

from __future__ import annotations

import numpy as np

GRAVITY = 9.81  # m/s^2
SPEED_OF_SOUND = 343.0  # m/s, air at 20 degC
END_CORRECTION = 0.6  # unflanged open end: delta = 0.6 * radius (Levine-Schwinger)
ML_PER_M3 = 1e6


def cylinder_capacity_ml(radius_m: float, height_m: float) -> float:
    """Inner volume of an upright cylindrical cup in millilitres."""
    return float(np.pi * radius_m**2 * height_m * ML_PER_M3)


def fill_height_m(volume_ml: float, radius_m: float) -> float:
    """Height of the liquid column in an upright cylinder holding `volume_ml`."""
    return float(volume_ml / ML_PER_M3 / (np.pi * radius_m**2))


def air_column_m(volume_ml: float, radius_m: float, height_m: float) -> float:
    """Length of the air column between the liquid surface and the rim (never negative)."""
    return max(height_m - fill_height_m(volume_ml, radius_m), 0.0)


def air_column_resonances(air_column: float, radius_m: float, n_modes: int = 3) -> np.ndarray:
    """Resonances of a pipe closed at the liquid and open at the rim.

    f_k = (2k - 1) c / (4 (L + 0.6 a)): only odd harmonics, and the pitch rises as L shrinks,
    which is what a listener hears when a cup fills.
    """
    k = np.arange(1, n_modes + 1)
    effective_length = max(air_column, 0.0) + END_CORRECTION * radius_m
    return (2 * k - 1) * SPEED_OF_SOUND / (4.0 * effective_length)


def fill_ml_from_resonance(first_mode_hz, radius_m: float, height_m: float):
    """The volume an upright cylinder holds when its air column's first mode sounds at `first_mode_hz`.

    The inverse of `air_column_resonances` (k = 1) through `air_column_m`: L = c / (4 f) - 0.6 a, and the
    liquid fills the rest of the height; clipped to [0, capacity] (a mode below the empty cup's means
    empty, above the full cup's means full). Works elementwise on arrays; f <= 0 (no mode heard) gives NaN.
    """
    f = np.asarray(first_mode_hz, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        air = SPEED_OF_SOUND / (4.0 * f) - END_CORRECTION * radius_m
    liquid = np.clip(height_m - air, 0.0, height_m)
    return np.where(f > 0, np.pi * radius_m**2 * liquid * ML_PER_M3, np.nan)
