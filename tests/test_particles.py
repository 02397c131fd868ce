"""The particle backend must count exactly: nothing pours upright, nearly everything at 120 deg."""

from __future__ import annotations

import numpy as np

from ucmr_policy.envs.particles import ParticleConfig, ParticlePour


def test_particles_conserve_count_and_pour_only_when_tilted():
    # 60 spheres (a ~50 ml fill) keep this to a few seconds; the physics is the benchmark's.
    pour = ParticlePour(cfg=ParticleConfig(n_particles=60))
    assert pour.model.nbody == 60 + 2  # world, cup, one body per sphere
    pour.settle(collar_s=0.4, open_s=0.2)
    assert pour.counts() == (60, 0, 0)

    upright = pour.sweep(0.0, duration_s=0.0, hold_s=0.3)
    assert (upright.inside == 60).all()
    assert abs(np.degrees(upright.tilt_rad).max()) < 1.0

    tilted = pour.sweep(np.radians(120.0), duration_s=1.0, hold_s=0.8)
    total = tilted.inside + tilted.poured + tilted.leaked
    assert (total == 60).all()  # every sphere is inside or has left: exact bookkeeping
    assert tilted.leaked[-1] == 0  # none escaped through a wall or the bottom
    assert tilted.poured[-1] >= 0.9 * 60
    assert np.degrees(tilted.tilt_rad[-1]) > 115.0
