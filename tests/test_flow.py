"""The reduced-order flow model: retention geometry, outflow laws, stream fate, bookkeeping."""

import numpy as np
import pytest

from ucmr_policy.constants import DEFAULT_CUP, TICK_S
from ucmr_policy.envs import flow
from ucmr_policy.envs.specs import CUPS, MATERIALS, SourceSpec
from ucmr_policy.physics import ML_PER_M3, fill_height_m

SOURCE = SourceSpec()
WATER, SAND = MATERIALS["water"], MATERIALS["sand"]


def test_retention_is_full_upright_and_empty_past_horizontal():
    """Empty past 90 deg and strictly monotone: the grid has to earn both.

    The first assertion is true by construction (`retention_tables` rescales the grid to the exact
    cylinder volume, and upright every cell is below the lip); it guards against a table indexed
    from the wrong end.
    """
    assert flow.retained_capacity_ml(SOURCE, WATER, 0.0) == pytest.approx(SOURCE.capacity_ml, rel=1e-3)
    assert flow.retained_capacity_ml(SOURCE, WATER, np.radians(95)) == pytest.approx(0.0, abs=1e-6)
    caps = [flow.retained_capacity_ml(SOURCE, WATER, np.radians(d)) for d in range(0, 91, 5)]
    assert np.all(np.diff(caps) < 0), "tilting further must always hold less"


def test_retention_matches_closed_form_before_surface_reaches_bottom():
    """While the tilted surface cuts only the side wall, V_cap = pi R^2 (H - R tan(theta)).

    That is the cylinder up to the mean surface height; the table comes from a chord-weighted grid,
    so this is an independent check of it.
    """
    r, h = SOURCE.radius_m, SOURCE.height_m
    for deg in (10, 30, 45, 55):
        theta = np.radians(deg)
        exact = np.pi * r**2 * (h - r * np.tan(theta)) * ML_PER_M3
        assert flow.retained_capacity_ml(SOURCE, WATER, theta) == pytest.approx(exact, rel=5e-3)


def test_sand_holds_more_than_water_at_the_same_tilt():
    """Sand's surface stands at its repose angle phi, so it keeps pi R^2 (H - R tan(theta - phi)).

    "More than water" is true by construction (the table is monotone and `effective_tilt` only
    subtracts); the closed form at theta - phi is not: it guards against the repose angle entering
    with the wrong sign or unit, or being applied to the wrong material.
    """
    r, h, phi = SOURCE.radius_m, SOURCE.height_m, np.radians(SAND.repose_angle_deg)
    for deg in (40, 60, 80):
        theta = np.radians(deg)
        assert flow.retained_capacity_ml(SOURCE, SAND, theta) > flow.retained_capacity_ml(SOURCE, WATER, theta) + 10
        exact = np.pi * r**2 * (h - r * np.tan(theta - phi)) * ML_PER_M3
        assert flow.retained_capacity_ml(SOURCE, SAND, theta) == pytest.approx(exact, rel=5e-3)


def test_free_surface_area_is_the_tilted_ellipse():
    """A plane tilted by theta cuts the cylinder in an ellipse of area pi R^2 / cos(theta).

    The weir head is excess / area, so this checks the other half of the geometry the weir uses
    (the table measures a 2 mm band above the lip, hence 2 %).
    """
    _, area_table = flow.retention_tables(SOURCE.radius_m, SOURCE.height_m)
    for deg in (30, 45, 55):
        theta = np.radians(deg)
        area = np.interp(theta, np.radians(np.linspace(0.0, 180.0, area_table.size)), area_table)
        assert area == pytest.approx(np.pi * SOURCE.radius_m**2 / np.cos(theta), rel=0.02)


def _weir_rate_m3_s(excess_m3: float, area_m2: float) -> float:
    """The sharp-crested weir law, written out here rather than taken from `flow`.

    Q = 2/3 C_d b sqrt(2 g) h^(3/2), with the head h = excess / free-surface area.
    """
    standard_gravity = 9.81
    head = max(excess_m3, 0.0) / area_m2
    return 2.0 / 3.0 * WATER.discharge_coefficient * SOURCE.lip_width_m * np.sqrt(2 * standard_gravity) * head**1.5


def _rk4_outflow_ml(excess_ml: float, area_m2: float, duration_s: float, steps: int = 200) -> float:
    """Volume leaving in `duration_s` by RK4 on dE/dt = -Q(E)."""
    excess, dt = excess_ml / ML_PER_M3, duration_s / steps
    for _ in range(steps):
        k1 = _weir_rate_m3_s(excess, area_m2)
        k2 = _weir_rate_m3_s(excess - 0.5 * dt * k1, area_m2)
        k3 = _weir_rate_m3_s(excess - 0.5 * dt * k2, area_m2)
        k4 = _weir_rate_m3_s(excess - dt * k3, area_m2)
        excess -= dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return excess_ml - excess * ML_PER_M3


@pytest.mark.parametrize("deg", (45, 62, 80))
def test_weir_closed_form_matches_direct_integration_of_the_weir_law(deg):
    """Per tick, `outflow_ml` equals an RK4 integration of the weir ODE written in this test.

    The retention geometry (V_cap, A) is read from the tables, which the tests above check against
    closed forms; the outflow law is written here without `flow`, so a wrong weir constant, exponent
    or head fails (a constant 3x too large gives 2.8x the outflow of a tick).
    """
    theta = np.radians(deg)
    capacity = flow.retained_capacity_ml(SOURCE, WATER, theta)
    _, area_table = flow.retention_tables(SOURCE.radius_m, SOURCE.height_m)
    area = float(np.interp(theta, np.radians(np.linspace(0.0, 180.0, area_table.size)), area_table))
    volume = capacity + 60.0
    for _ in range(6):  # the head falls from tick to tick, so each tick tests a different head
        out, head = flow.outflow_ml(SOURCE, WATER, volume, theta, TICK_S)
        assert head == pytest.approx((volume - capacity) / ML_PER_M3 / area, rel=1e-9)
        assert out > 1.0
        assert out == pytest.approx(_rk4_outflow_ml(volume - capacity, area, TICK_S), rel=1e-6)
        volume -= out


def test_water_rate_grows_with_head_but_sand_rate_does_not():
    """True by construction of the two laws (h^1.5 against a constant rate).

    Guards against swapping the laws between materials, or a granular ramp reaching past 5 ml.
    """
    rates_w, rates_s = [], []
    for extra in (5.0, 20.0, 60.0):
        theta = np.radians(60)
        vw = flow.retained_capacity_ml(SOURCE, WATER, theta) + extra
        vs = flow.retained_capacity_ml(SOURCE, SAND, theta) + extra
        rates_w.append(flow.outflow_ml(SOURCE, WATER, vw, theta, 0.01)[0])
        rates_s.append(flow.outflow_ml(SOURCE, SAND, vs, theta, 0.01)[0])
    assert rates_w[0] < rates_w[1] < rates_w[2]
    assert max(rates_s) - min(rates_s) < 1e-9


def test_no_outflow_below_the_lip():
    """True by construction (`outflow_ml` returns early for no excess); guards against a leak."""
    theta = np.radians(30)
    below = flow.retained_capacity_ml(SOURCE, WATER, theta) - 1.0
    assert flow.outflow_ml(SOURCE, WATER, below, theta, 1.0) == (0.0, 0.0)


def test_stream_fate_depends_on_where_it_crosses_the_rim():
    """Ballistics decide in or out; a fast stream from just behind the cup flies over it.

    The last check passes the liquid level in and reads it back as the landing height: true by
    construction, it guards against a stream that lands on the cup's bottom through the liquid.
    """
    cup = CUPS[DEFAULT_CUP]
    center = np.array([0.5, 0.0, 0.0])
    lip_above = center + [0.0, 0.0, cup.height_m + 0.05]
    hit = flow.stream_path(lip_above, np.zeros(3), center, cup, 0.0, 0.0)
    assert hit.lands_in_cup and hit.points[-1][2] == pytest.approx(0.0, abs=1e-6)
    miss = flow.stream_path(lip_above + [0.1, 0, 0], np.zeros(3), center, cup, 0.0, 0.0)
    assert not miss.lands_in_cup
    over = flow.stream_path(lip_above - [0.02, 0, 0], np.array([2.0, 0, 0]), center, cup, 0.0, 0.0)
    assert not over.lands_in_cup
    level = fill_height_m(100.0, cup.radius_m)
    assert flow.stream_path(lip_above, np.zeros(3), center, cup, level, 0.0).points[-1][2] == pytest.approx(level)


def test_overflow_goes_to_the_table_and_volume_is_conserved():
    """The overflow split and the clamp to what is left are checked values.

    The final sum is true by construction (`transfer` adds to `in_target` or `spilled` exactly what
    it takes from `remaining`); it guards against a branch that forgets one of the accumulators.
    """
    vol = flow.Volumes(initial=300.0, remaining=300.0)
    kept, spilled = vol.transfer(250.0, into_cup=True, cup_capacity_ml=200.0)
    assert (kept, spilled) == (200.0, 50.0)
    vol.transfer(80.0, into_cup=False, cup_capacity_ml=200.0)
    assert vol.remaining == pytest.approx(0.0) and vol.spilled == pytest.approx(100.0)
    assert vol.remaining + vol.in_target + vol.spilled == pytest.approx(vol.initial)
