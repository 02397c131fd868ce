"""The reduced-order flow model: retention geometry, outflow laws, stream fate, bookkeeping."""

import numpy as np
import pytest

from ucmr_policy.envs import flow
from ucmr_policy.envs.specs import CUPS, MATERIALS, SourceSpec
from ucmr_policy.physics import fill_height_m

SOURCE = SourceSpec()
WATER, SAND = MATERIALS["water"], MATERIALS["sand"]


def test_retention_is_full_upright_and_empty_past_horizontal():
    assert flow.retained_capacity_ml(SOURCE, WATER, 0.0) == pytest.approx(SOURCE.capacity_ml, rel=1e-3)
    assert flow.retained_capacity_ml(SOURCE, WATER, np.radians(95)) == pytest.approx(0.0, abs=1e-6)
    caps = [flow.retained_capacity_ml(SOURCE, WATER, np.radians(d)) for d in range(0, 91, 5)]
    assert np.all(np.diff(caps) < 0), "tilting further must always hold less"


def test_retention_matches_closed_form_before_surface_reaches_bottom():
    # While the tilted surface cuts only the side wall the retained volume is that of the
    # cylinder up to the mean surface height: pi R^2 (H - R tan(theta)).
    r, h = SOURCE.radius_m, SOURCE.height_m
    for deg in (10, 30, 45, 55):
        theta = np.radians(deg)
        exact = np.pi * r**2 * (h - r * np.tan(theta)) * 1e6
        assert flow.retained_capacity_ml(SOURCE, WATER, theta) == pytest.approx(exact, rel=5e-3)


def test_sand_holds_more_than_water_at_the_same_tilt():
    for deg in (40, 60, 80):
        theta = np.radians(deg)
        assert flow.retained_capacity_ml(SOURCE, SAND, theta) > flow.retained_capacity_ml(SOURCE, WATER, theta) + 10


def test_weir_closed_form_matches_fine_integration():
    theta, volume, dt = np.radians(62), 300.0, 0.05
    exact, _ = flow.outflow_ml(SOURCE, WATER, volume, theta, dt)
    v, n = volume, 2000
    for _ in range(n):  # explicit Euler with tiny steps of the same law
        out, _ = flow.outflow_ml(SOURCE, WATER, v, theta, dt / n)
        v -= out
    assert exact > 1.0
    assert exact == pytest.approx(volume - v, rel=2e-3)


def test_water_rate_grows_with_head_but_sand_rate_does_not():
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
    theta = np.radians(30)
    below = flow.retained_capacity_ml(SOURCE, WATER, theta) - 1.0
    assert flow.outflow_ml(SOURCE, WATER, below, theta, 1.0) == (0.0, 0.0)


def test_stream_fate_depends_on_where_it_crosses_the_rim():
    cup = CUPS["white_200ml"]
    center = np.array([0.5, 0.0, 0.0])
    lip_above = center + [0.0, 0.0, cup.height_m + 0.05]
    hit = flow.stream_path(lip_above, np.zeros(3), center, cup, 0.0, 0.0)
    assert hit.lands_in_cup and hit.points[-1][2] == pytest.approx(0.0, abs=1e-6)
    miss = flow.stream_path(lip_above + [0.1, 0, 0], np.zeros(3), center, cup, 0.0, 0.0)
    assert not miss.lands_in_cup
    # A fast stream from just behind the cup flies over it.
    over = flow.stream_path(lip_above - [0.02, 0, 0], np.array([2.0, 0, 0]), center, cup, 0.0, 0.0)
    assert not over.lands_in_cup
    level = fill_height_m(100.0, cup.radius_m)
    assert flow.stream_path(lip_above, np.zeros(3), center, cup, level, 0.0).points[-1][2] == pytest.approx(level)


def test_overflow_goes_to_the_table_and_volume_is_conserved():
    vol = flow.Volumes(initial=300.0, remaining=300.0)
    kept, spilled = vol.transfer(250.0, into_cup=True, cup_capacity_ml=200.0)
    assert (kept, spilled) == (200.0, 50.0)
    vol.transfer(80.0, into_cup=False, cup_capacity_ml=200.0)
    assert vol.remaining == pytest.approx(0.0) and vol.spilled == pytest.approx(100.0)
    assert vol.remaining + vol.in_target + vol.spilled == pytest.approx(vol.initial)
