"""Optional particle backend: a tilting source cup full of MuJoCo spheres, to check the flow model.

The simulator itself uses the reduced-order flow model (envs/flow.py) because particles are slow
and noisy. This module exists to validate that model: it builds the source cup of `SourceSpec`
(16 box staves plus a bottom) on a hinge through its lip, fills it with a few hundred spheres,
tilts it slowly about world y with a position actuator, and counts particles that leave over the
rim. Choices that keep it stable:

* 3 slide joints per sphere, not a free joint: tiny free spheres' rotations diverge.
* Hinge armature 1: without it the cup/particle coupling explodes.
* "Water" is frictionless (condim 1); "sand" uses condim 3 with a moderate mu.
* The cup is filled through a temporary collar above the rim (the loose initial lattice is taller
  than the cup); the collar's contacts are switched off once the spheres have settled.

Counting is by position in the cup frame, so it is exact: every sphere is either inside the
interior or not, and inside + out == N always. Each sphere that leaves is also checked for *how*
it left: through the mouth (poured) or through a wall/bottom (leaked, which would be a bug).

Spheres are a granular medium, not a liquid: even frictionless ones jam and pour ~15 deg later
than a horizontal-surface liquid would (benchmarks/validate_flow_vs_particles.py measures it).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ucmr_policy.envs.specs import SourceSpec
from ucmr_policy.physics import ML_PER_M3

N_STAVES = 16


@dataclass(frozen=True)
class ParticleConfig:
    """Spheres and solver settings. Friction 0 means frictionless "water" (condim 1)."""

    radius_m: float = 0.005
    n_particles: int | None = None  # None: from fill_ml and packing_fraction
    fill_ml: float = 300.0  # bulk volume the spheres should occupy when settled
    packing_fraction: float = 0.6  # random packing, used only to choose n_particles
    friction: float = 0.0
    polydispersity: float = 0.0  # radii uniform in radius_m * (1 +- this); 0.15-0.3 changed little
    density: float = 1000.0
    timestep: float = 0.002
    solver: str = "CG"
    iterations: int = 30
    cone: str = "elliptic"  # CG with a pyramidal cone explodes once spheres have friction
    # Stiff contacts (time constant 2.5 timesteps): the default 0.02 s lets a 15-layer column
    # of spheres interpenetrate to a packing fraction of 0.93 instead of ~0.63.
    contact_timeconst_s: float = 0.005
    contact_dmax: float = 0.99
    tilt_kp: float = 400.0
    tilt_kv: float = 40.0  # critically damped with armature 1
    seed: int = 0

    @property
    def count(self) -> int:
        if self.n_particles is not None:
            return int(self.n_particles)
        return particle_count(self.fill_ml, self.radius_m, self.packing_fraction)


def particle_count(fill_ml: float, radius_m: float, packing_fraction: float) -> int:
    """Spheres whose random packing fills `fill_ml` of bulk volume."""
    sphere_ml = 4.0 / 3.0 * np.pi * radius_m**3 * ML_PER_M3
    return max(1, round(fill_ml * packing_fraction / sphere_ml))


def particle_radii(cfg: ParticleConfig) -> np.ndarray:
    """Per-sphere radii, scaled so their mean volume is that of a `radius_m` sphere."""
    rng = np.random.default_rng(cfg.seed + 1)
    u = rng.uniform(1 - cfg.polydispersity, 1 + cfg.polydispersity, size=cfg.count)
    return cfg.radius_m * u / np.cbrt(np.mean(u**3))


def stave_apothem_m(source: SourceSpec) -> float:
    """Inner apothem of the 16-gon whose area equals the circle's, so volumes match the model."""
    return source.radius_m * np.sqrt(np.pi / (N_STAVES * np.tan(np.pi / N_STAVES)))


def _initial_positions(source: SourceSpec, cfg: ParticleConfig) -> np.ndarray:
    """Jittered hexagonal layers inside the cup (+collar), in the cup frame (origin at the lip)."""
    rng = np.random.default_rng(cfg.seed)
    r, a = cfg.radius_m * (1 + cfg.polydispersity), stave_apothem_m(source)
    spacing = 2.1 * r
    reach = a - r - 0.1 * r
    grid = np.arange(-reach, reach + 1e-9, spacing)
    layer = []
    for j, y in enumerate(np.arange(-reach, reach + 1e-9, spacing * np.sqrt(3) / 2)):
        for x in grid + (spacing / 2 if j % 2 else 0.0):
            if np.hypot(x, y) <= reach:
                layer.append((x, y))
    layer = np.asarray(layer)
    pos = []
    k = 0
    while len(pos) < cfg.count:
        z = r * 1.1 + k * spacing
        shift = (spacing / 2 if k % 2 else 0.0, 0.0)
        for x, y in layer:
            if len(pos) == cfg.count:
                break
            if np.hypot(x + shift[0], y) <= reach:
                pos.append((x + shift[0], y + shift[1], z))
        k += 1
    pos = np.asarray(pos)
    pos[:, :2] += rng.uniform(-0.08 * r, 0.08 * r, size=(len(pos), 2))
    pos[:, 0] -= a  # cup axis at x = -a, the lip at the origin
    pos[:, 2] -= source.height_m  # inner bottom at z = -H
    return pos


def build_mjcf(source: SourceSpec, cfg: ParticleConfig) -> tuple[str, float]:
    """MJCF text and the collar height needed to hold the initial (loose) lattice."""
    r, w, h = cfg.radius_m, source.wall_m, source.height_m
    a = stave_apothem_m(source)
    pos = _initial_positions(source, cfg)
    radii = particle_radii(cfg)
    collar = max(float(pos[:, 2].max() + h) + 2 * radii.max() - h, 0.0) + 0.01
    if cfg.friction > 0:
        contact = f'condim="3" friction="{cfg.friction} 0.005 0.0001"'
    else:
        contact = 'condim="1"'
    contact += f' solref="{cfg.contact_timeconst_s} 1" solimp="0.9 {cfg.contact_dmax} 0.001"'
    half_width = a * np.tan(np.pi / N_STAVES) + w / 2
    staves = []
    for i in range(N_STAVES):
        ang = 2 * np.pi * i / N_STAVES
        cx, cy = -a + (a + w / 2) * np.cos(ang), (a + w / 2) * np.sin(ang)
        staves.append(
            f'<geom name="wall{i}" size="{w / 2} {half_width} {h / 2}" pos="{cx} {cy} {-h / 2}" euler="0 0 {ang}"/>'
        )
        staves.append(
            f'<geom name="collar{i}" size="{w / 2} {half_width} {collar / 2}" '
            f'pos="{cx} {cy} {collar / 2}" euler="0 0 {ang}" rgba="1 1 1 0.2"/>'
        )
    bodies = "\n".join(
        f'<body name="p{i}" pos="{x:.6f} {y:.6f} {z:.6f}" childclass="particle">'
        f'<joint axis="1 0 0"/><joint axis="0 1 0"/><joint axis="0 0 1"/><geom size="{radii[i]:.6f}"/></body>'
        for i, (x, y, z) in enumerate(pos)
    )
    # The cup body sits at the lip: world origin. Particles are world children, placed at t=0.
    xml = f"""
<mujoco model="particle_pour">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{cfg.timestep}" integrator="implicitfast" solver="{cfg.solver}"
          iterations="{cfg.iterations}" cone="{cfg.cone}"/>
  <size memory="64M"/>
  <default>
    <default class="cup"><geom type="box" {contact} density="2000" rgba="0.75 0.2 0.15 0.4"/>
    </default>
    <default class="particle">
      <joint type="slide" damping="0"/>
      <geom type="sphere" size="{r}" density="{cfg.density}" {contact} rgba="0.25 0.5 0.95 1"/>
    </default>
  </default>
  <worldbody>
    <body name="cup" childclass="cup">
      <joint name="tilt" type="hinge" axis="0 1 0" armature="1" damping="0"/>
      <geom name="bottom" type="cylinder" size="{a + w} {w / 2}" pos="{-a} 0 {-h - w / 2}"/>
      {"".join(staves)}
    </body>
    {bodies}
  </worldbody>
  <actuator>
    <position name="tilt" joint="tilt" kp="{cfg.tilt_kp}" kv="{cfg.tilt_kv}"/>
  </actuator>
</mujoco>"""
    return xml, collar


@dataclass
class Sweep:
    """A tilt sweep's samples: actual hinge angle and sphere counts at each sample."""

    time_s: np.ndarray
    tilt_rad: np.ndarray
    inside: np.ndarray
    poured: np.ndarray
    leaked: np.ndarray
    n_particles: int

    @property
    def poured_fraction(self) -> np.ndarray:
        return (self.poured + self.leaked) / self.n_particles


class ParticlePour:
    """One tilting cup of spheres. `settle()` first, then `sweep()` or `hold()`."""

    def __init__(self, source: SourceSpec | None = None, cfg: ParticleConfig | None = None):
        self.source = source or SourceSpec()
        self.cfg = cfg or ParticleConfig()
        xml, self.collar_m = build_mjcf(self.source, self.cfg)
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.n = self.cfg.count
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"p{i}") for i in range(self.n)]
        self._home = m.body_pos[ids].copy()
        self._qadr = np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in ids])
        self._tilt_adr = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "tilt")]
        self._collar = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"collar{i}") for i in range(N_STAVES)]
        self._a = stave_apothem_m(self.source)
        self._r_out = self._a / np.cos(np.pi / N_STAVES)  # circumradius of the 16-gon
        self.exit = np.zeros(self.n, dtype=np.int8)  # 0 inside, 1 poured, 2 leaked
        self._near_mouth = np.zeros(self.n, dtype=bool)
        self.fill_height_m = float("nan")
        self._target = 0.0  # current tilt target (rad)

    # --- geometry -----------------------------------------------------------------------------
    @property
    def tilt_rad(self) -> float:
        return float(self.data.qpos[self._tilt_adr])

    def positions_cup_frame(self) -> np.ndarray:
        """Sphere centres in the cup frame: (radial from the axis, y, height above inner bottom)."""
        q = self.data.qpos
        world = self._home + np.stack([q[self._qadr], q[self._qadr + 1], q[self._qadr + 2]], 1)
        th = self.tilt_rad
        c, s = np.cos(th), np.sin(th)
        # p_local = R_y(th)^T p_world (the lip, hence the hinge, is the world origin).
        x = c * world[:, 0] - s * world[:, 2]
        z = s * world[:, 0] + c * world[:, 2]
        return np.stack([x + self._a, world[:, 1], z + self.source.height_m], 1)

    def _update_exits(self) -> None:
        p = self.positions_cup_frame()
        radial = np.hypot(p[:, 0], p[:, 1])
        h = self.source.height_m
        inside = (radial <= self._r_out) & (p[:, 2] >= 0.0) & (p[:, 2] <= h)
        # Over the mouth or the rim top since it was last inside: it crossed the mouth plane.
        over_mouth = (p[:, 2] > h) & (radial <= self._r_out + self.source.wall_m + 2 * self.cfg.radius_m)
        self._near_mouth = over_mouth | (self._near_mouth & ~inside)
        new = (self.exit == 0) & ~inside
        self.exit[new & self._near_mouth] = 1
        self.exit[new & ~self._near_mouth] = 2

    def counts(self) -> tuple[int, int, int]:
        """(inside, poured over the rim, leaked through a wall); they always sum to N."""
        return (int((self.exit == 0).sum()), int((self.exit == 1).sum()), int((self.exit == 2).sum()))

    # --- running ------------------------------------------------------------------------------
    def _step(self, n_steps: int, target: float | None = None, track: bool = True) -> None:
        for _ in range(n_steps):
            if target is not None:
                self.data.ctrl[0] = target
            mujoco.mj_step(self.model, self.data)
            if track:
                self._update_exits()
            if not np.isfinite(self.data.qpos).all():
                raise FloatingPointError("particle simulation diverged")

    def settle(self, collar_s: float = 1.0, open_s: float = 0.4) -> float:
        """Let the spheres fall into a packing, drop the collar, return the measured fill height.

        The fill height is 2 x the mean centre height: centres of a uniform packing from 0 to h
        are spread evenly over it, so their mean is h/2 (robust to the ragged top layer).
        """
        self._step(int(round(collar_s / self.cfg.timestep)), target=0.0, track=False)
        for g in self._collar:
            self.model.geom_contype[g] = 0
            self.model.geom_conaffinity[g] = 0
            self.model.geom_rgba[g, 3] = 0.0
        self._near_mouth[:] = False
        self._step(int(round(open_s / self.cfg.timestep)), target=0.0)
        p = self.positions_cup_frame()
        keep = self.exit == 0
        self.fill_height_m = float(2.0 * p[keep, 2].mean())
        return self.fill_height_m

    @property
    def packing_fraction(self) -> float:
        """Measured solid fraction of the settled fill (sphere volume / bulk volume)."""
        bulk = np.pi * self.source.radius_m**2 * self.fill_height_m
        return float(self.n * 4.0 / 3.0 * np.pi * self.cfg.radius_m**3 / bulk)

    def kinetic_energy(self) -> float:
        mujoco.mj_energyVel(self.model, self.data)
        return float(self.data.energy[1])

    def sweep(
        self,
        end_rad: float,
        duration_s: float,
        sample_s: float = 0.02,
        start_rad: float | None = None,
        hold_s: float = 0.0,
        progress=None,
    ) -> Sweep:
        """Ramp the tilt target linearly (from the last target) to `end_rad`, then hold.

        Samples every `sample_s`; times are simulation times, so sweeps concatenate.
        """
        start_rad = self._target if start_rad is None else start_rad
        steps_per_sample = max(1, int(round(sample_s / self.cfg.timestep)))
        n_samples = self.sweep_samples(duration_s, sample_s, hold_s)
        t0 = float(self.data.time)
        rows = []
        for _ in range(n_samples):
            t = float(self.data.time) - t0
            frac = min(t / duration_s, 1.0) if duration_s > 0 else 1.0
            self._target = start_rad + frac * (end_rad - start_rad)
            self._step(steps_per_sample, target=self._target)
            rows.append((float(self.data.time), self.tilt_rad, *self.counts()))
            if progress is not None:
                progress.update(1)
        self._target = end_rad
        return _sweep_from_rows(rows, self.n)

    def sweep_samples(self, duration_s: float, sample_s: float = 0.02, hold_s: float = 0.0) -> int:
        """How many samples `sweep` will take (for progress bars)."""
        steps_per_sample = max(1, int(round(sample_s / self.cfg.timestep)))
        return int(round((duration_s + hold_s) / (steps_per_sample * self.cfg.timestep)))

    def staircase(
        self, angles_rad, move_s: float = 0.1, hold_s: float = 0.6, sample_s: float = 0.02, progress=None
    ) -> tuple[Sweep, np.ndarray]:
        """Step the tilt through `angles_rad`, holding each so the outflow settles (quasi-static).

        Returns every sample and the index of each step's last sample (its settled value). Stops
        early once the cup is empty: later steps would only cost time.
        """
        parts, ends, n = [], [], 0
        for ang in angles_rad:
            part = self.sweep(float(ang), move_s, sample_s, hold_s=hold_s)
            parts.append(part)
            n += len(part.time_s)
            ends.append(n - 1)
            if progress is not None:
                progress.update(1)
            if part.inside[-1] == 0:
                break
        cat = [
            np.concatenate([getattr(p, f) for p in parts]) for f in ("time_s", "tilt_rad", "inside", "poured", "leaked")
        ]
        return Sweep(*cat, n_particles=self.n), np.asarray(ends)


def _sweep_from_rows(rows: list, n: int) -> Sweep:
    arr = np.asarray(rows, dtype=float).reshape(-1, 5)
    return Sweep(arr[:, 0], arr[:, 1], arr[:, 2].astype(int), arr[:, 3].astype(int), arr[:, 4].astype(int), n)
