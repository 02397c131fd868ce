"""Poured fraction vs tilt: MuJoCo spheres (envs/particles.py) against the flow model (envs/flow.py).

Why: the simulator pours with a reduced-order model, V_cap(theta) = interior below the plane
through the lip (sand: V_cap(theta - repose)). This script checks that curve against a particle
simulation of the same source cup (SourceSpec(): r 3.5 cm, h 12 cm) tilted about world y.

Fair comparison. N spheres are chosen so that their packing fills 300 ml (packing fraction per
case, as measured by this script: ~0.64 frictionless, 0.60 at mu 0.1, 0.55 at mu 0.3). The packing
depends on friction and contact stiffness, so after settling we still *measure* the fill height h
(2 x the mean sphere-centre height: centres of a uniform packing from 0 to h average h/2) and run
the flow model from that bulk volume V0 = pi r^2 h. Both curves are "fraction of the initial
contents that has left", so packing drops out: spheres (N - N_inside) / N, flow (quasi-static)
max(V0 - V_cap(theta), 0) / V0. A third curve integrates `flow.outflow_ml` along the spheres'
actual tilt trajectory (the model's rate laws; NaN once the spheres are all out and we stop).

Quasi-static protocol: ramp at 8 deg/s to a tilt where nothing pours yet, then 2.5 deg steps,
each held 0.6 s; a step's settled value is its last sample. Sphere beds creep, so slower is later
still: for water the 50 %-poured tilt was 89 / 85.5 / 83 deg for 8 / 16 / 32 s ramps to 130 deg
and 84 / 82 / 80 deg for 0.3 / 0.6 / 0.9 s holds, against 68.5 deg in the flow model.

Metrics: pour-start tilt (2 % poured), tilt at 50 %, mean |difference| over the whole sweep
(2.5 deg grid, 0..end) and over the pouring window only, and the repose angle that best fits the
spheres when put into the flow model (how "granular" the spheres behave).

Run from the repo root:  PYTHONPATH=. .venv/bin/python benchmarks/validate_flow_vs_particles.py
Writes results/flow_vs_particles.{json,png}; the last stdout line is one JSON summary object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ucmr_policy.envs import flow
from ucmr_policy.envs.particles import ParticleConfig, ParticlePour
from ucmr_policy.envs.specs import MATERIALS, SourceSpec
from ucmr_policy.physics import ML_PER_M3

RESULTS = Path(__file__).resolve().parents[1] / "results"
START_FRACTION = 0.02  # "pouring has begun": 2 % of the contents (~7 spheres) has left

# (case, flow-model material, sphere friction, grain density kg/m^3, packing fraction, stairs from
# deg). Friction 0 is the closest spheres get to water; sand runs at two mu to show how much pour
# start depends on it. Below "stairs from" neither model pours, so it is ramped through quickly.
CASES = (
    ("sand_mu0.3", "sand", 0.3, 2500.0, 0.55, 60.0),
    ("sand_mu0.1", "sand", 0.1, 2500.0, 0.60, 60.0),
    ("water", "water", 0.0, 1000.0, 0.64, 40.0),
)


def flow_static_fraction(source: SourceSpec, material, v0_ml: float, tilt_rad) -> np.ndarray:
    """Quasi-static flow model: what no longer fits below the lip plane, as a fraction of V0."""
    cap = np.array([flow.retained_capacity_ml(source, material, t) for t in np.ravel(tilt_rad)])
    return np.clip(v0_ml - cap, 0.0, None) / v0_ml


def flow_dynamic_fraction(source: SourceSpec, material, v0_ml: float, time_s, tilt_rad):
    """Flow model with its outflow laws, driven by the spheres' tilt trajectory sample by sample."""
    volume, out = v0_ml, [0.0]
    for dt, th in zip(np.diff(time_s), tilt_rad[:-1], strict=True):
        dv, _ = flow.outflow_ml(source, material, volume, float(th), float(dt))
        volume -= dv
        out.append(v0_ml - volume)
    return np.asarray(out) / v0_ml


def on_grid(tilt_rad: np.ndarray, fraction: np.ndarray, grid_deg: np.ndarray) -> np.ndarray:
    """The fraction when the tilt first reached each grid angle (the ramp is monotone-ish)."""
    reached = np.maximum.accumulate(np.degrees(tilt_rad))
    idx = np.clip(np.searchsorted(reached, grid_deg - 1e-6), 0, len(fraction) - 1)
    return fraction[idx]


def first_tilt(grid_deg: np.ndarray, fraction: np.ndarray, level: float) -> float | None:
    hit = np.nonzero(fraction >= level)[0]
    return float(grid_deg[hit[0]]) if len(hit) else None


def fit_repose_deg(source, material, v0_ml, grid_deg, spheres) -> tuple[float, float]:
    """Repose angle that brings the flow model's static curve closest to the spheres (MAD)."""
    best = (0.0, np.inf)
    for phi in np.arange(0.0, 60.01, 0.5):
        mat = dataclasses.replace(material, repose_angle_deg=float(phi))
        mad = float(np.abs(flow_static_fraction(source, mat, v0_ml, np.radians(grid_deg)) - spheres).mean())
        if mad < best[1]:
            best = (float(phi), mad)
    return best


def run_case(args: tuple) -> dict:
    """Settle, ramp, step through the tilts and compare one case; runs in a worker process."""
    name, material_name, friction, density, packing, stairs_from, opts, position = args
    source, material = SourceSpec(), MATERIALS[material_name]
    cfg = ParticleConfig(
        radius_m=opts["radius_mm"] / 1000,
        fill_ml=opts["fill_ml"],
        packing_fraction=opts["packing"] or packing,
        friction=friction,
        density=density,
    )
    step = opts["step_deg"]
    wall0 = time.perf_counter()
    pour = ParticlePour(source, cfg)
    h = pour.settle()
    inside0 = pour.counts()[0]
    ramp = pour.sweep(np.radians(stairs_from), stairs_from / opts["ramp_deg_s"])
    stair_deg = np.arange(stairs_from + step, opts["end_deg"] + 1e-9, step)
    with tqdm(total=len(stair_deg), desc=f"{name:>10}", position=position, mininterval=1.0) as bar:
        stairs, ends = pour.staircase(np.radians(stair_deg), opts["move_s"], opts["hold_s"], progress=bar)
        bar.update(bar.total - bar.n)  # steps skipped once the cup ran empty
    wall = time.perf_counter() - wall0

    v0 = float(np.pi * source.radius_m**2 * h * ML_PER_M3)
    n_ramp = int(round(stairs_from / step))
    grid = np.arange(0, n_ramp + len(stair_deg) + 1) * step
    settled = np.ones(len(stair_deg))  # steps skipped after the cup ran empty: all out
    settled[: len(ends)] = stairs.poured_fraction[ends]
    spheres = np.concatenate([on_grid(ramp.tilt_rad, ramp.poured_fraction, grid[: n_ramp + 1]), settled])
    static = flow_static_fraction(source, material, v0, np.radians(grid))
    t_all = np.concatenate([ramp.time_s, stairs.time_s])
    dyn_all = flow_dynamic_fraction(source, material, v0, t_all, np.concatenate([ramp.tilt_rad, stairs.tilt_rad]))
    dynamic = np.full(len(grid), np.nan)
    dynamic[: n_ramp + 1] = on_grid(ramp.tilt_rad, dyn_all[: len(ramp.time_s)], grid[: n_ramp + 1])
    dynamic[n_ramp + 1 : n_ramp + 1 + len(ends)] = dyn_all[len(ramp.time_s) + ends]

    diff = np.abs(spheres - static)
    window = ((spheres > START_FRACTION) & (spheres < 1 - START_FRACTION)) | (
        (static > START_FRACTION) & (static < 1 - START_FRACTION)
    )
    phi_fit, mad_fit = fit_repose_deg(source, material, v0, grid, spheres)
    total = np.concatenate([ramp.inside + ramp.poured + ramp.leaked, stairs.inside + stairs.poured + stairs.leaked])
    dyn_ok = ~np.isnan(dynamic)
    return {
        "name": name,
        "material": material_name,
        "friction": friction,
        "n_particles": pour.n,
        "radius_m": cfg.radius_m,
        "fill_height_m": h,
        "fill_ml": v0,
        "packing_fraction": pour.packing_fraction,
        "inside_after_settle": inside0,
        "poured_during_ramp": int(ramp.poured[-1]),
        "stairs_from_deg": stairs_from,
        "conserved": bool((total == pour.n).all()),
        "leaked": int(stairs.leaked[-1]),
        "final_poured_fraction": float(spheres[-1]),
        "pour_start_deg": {
            "particles": first_tilt(grid, spheres, START_FRACTION),
            "flow": first_tilt(grid, static, START_FRACTION),
            "flow_dynamic": first_tilt(grid[dyn_ok], dynamic[dyn_ok], START_FRACTION),
        },
        "half_poured_deg": {
            "particles": first_tilt(grid, spheres, 0.5),
            "flow": first_tilt(grid, static, 0.5),
            "flow_dynamic": first_tilt(grid[dyn_ok], dynamic[dyn_ok], 0.5),
        },
        "mad_sweep": float(diff.mean()),
        "mad_pouring_window": float(diff[window].mean()) if window.any() else 0.0,
        "max_abs_diff": float(diff.max()),
        "mad_vs_dynamic": float(np.abs(spheres - dynamic)[dyn_ok].mean()),
        "model_repose_deg": material.repose_angle_deg,
        "fitted_repose_deg": phi_fit,
        "mad_after_fit": mad_fit,
        "sim_s": float(stairs.time_s[-1]),
        "wall_s": wall,
        "curves": {
            "tilt_deg": grid.tolist(),
            "particles": spheres.tolist(),
            "flow": static.tolist(),
            "flow_dynamic": [None if np.isnan(v) else float(v) for v in dynamic],
        },
    }


def plot(cases: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    source = SourceSpec()
    fig, axes = plt.subplots(1, len(cases), figsize=(5 * len(cases), 4), sharey=True, squeeze=False)
    for ax, c in zip(axes[0], cases, strict=True):
        cur = c["curves"]
        dyn = [np.nan if v is None else v for v in cur["flow_dynamic"]]
        ax.plot(
            cur["tilt_deg"], cur["particles"], "k.-", lw=2, label=f"spheres (N={c['n_particles']}, mu={c['friction']})"
        )
        ax.plot(
            cur["tilt_deg"], cur["flow"], "C0-", label=f"flow, quasi-static (repose {c['model_repose_deg']:.0f} deg)"
        )
        ax.plot(cur["tilt_deg"], dyn, "C0--", label="flow, outflow laws on the same tilts")
        fitted = dataclasses.replace(MATERIALS[c["material"]], repose_angle_deg=c["fitted_repose_deg"])
        ax.plot(
            cur["tilt_deg"],
            flow_static_fraction(source, fitted, c["fill_ml"], np.radians(cur["tilt_deg"])),
            "C1:",
            label=f"flow, fitted repose {c['fitted_repose_deg']:.1f} deg",
        )
        ax.set_title(f"{c['name']}: fill {c['fill_ml']:.0f} ml, MAD {c['mad_sweep']:.3f}")
        ax.set_xlabel("tilt (deg)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel("fraction poured")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="*", default=[c[0] for c in CASES])
    ap.add_argument("--radius-mm", type=float, default=5.0)
    ap.add_argument("--fill-ml", type=float, default=300.0)
    ap.add_argument(
        "--packing", type=float, default=None, help="packing fraction used to choose N (default: measured, per case)"
    )
    ap.add_argument("--end-deg", type=float, default=130.0)
    ap.add_argument("--step-deg", type=float, default=2.5)
    ap.add_argument("--move-s", type=float, default=0.1, help="time to move one step")
    ap.add_argument("--hold-s", type=float, default=0.6, help="settling time at each step")
    ap.add_argument("--ramp-deg-s", type=float, default=8.0, help="ramp rate before the stairs")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--out", type=Path, default=RESULTS / "flow_vs_particles", help="output stem: writes STEM.json and STEM.png"
    )
    a = ap.parse_args()
    opts = {
        k: getattr(a, k)
        for k in ("radius_mm", "fill_ml", "packing", "end_deg", "step_deg", "move_s", "hold_s", "ramp_deg_s")
    }
    chosen = [c for c in CASES if c[0] in a.cases]  # slowest first, for the worker pool
    jobs = [(*c, opts, i) for i, c in enumerate(chosen)]
    t0 = time.perf_counter()
    if a.jobs > 1 and len(jobs) > 1:
        ctx = mp.get_context("spawn")  # one shared lock keeps the workers' bars apart
        with ctx.Pool(min(a.jobs, len(jobs)), initializer=tqdm.set_lock, initargs=(ctx.RLock(),)) as pool:
            results = pool.map(run_case, jobs, chunksize=1)
    else:
        results = [run_case(j) for j in jobs]
    runtime = time.perf_counter() - t0
    results.reverse()  # water first

    print(
        f"\n{'case':>11} {'N':>4} {'fill ml':>7} {'phi':>5} | {'start deg':>13} | "
        f"{'50% deg':>13} | {'MAD':>5} {'MADpour':>7} {'max':>5} | {'fit rep':>7} "
        f"{'MADfit':>6} | {'leak':>4} {'wall s':>6}"
    )
    print(f"{'':>11} {'':>4} {'':>7} {'':>5} | {'sph / flow':>13} | {'sph / flow':>13} |")
    for r in results:
        s, hp = r["pour_start_deg"], r["half_poured_deg"]
        print(
            f"{r['name']:>11} {r['n_particles']:>4} {r['fill_ml']:>7.0f} "
            f"{r['packing_fraction']:>5.2f} | {s['particles']!s:>5} / {s['flow']!s:>5} | "
            f"{hp['particles']!s:>5} / {hp['flow']!s:>5} | {r['mad_sweep']:>5.3f} "
            f"{r['mad_pouring_window']:>7.3f} {r['max_abs_diff']:>5.2f} | "
            f"{r['fitted_repose_deg']:>7.1f} {r['mad_after_fit']:>6.3f} | {r['leaked']:>4} "
            f"{r['wall_s']:>6.0f}"
        )

    json_path, png_path = a.out.with_suffix(".json"), a.out.with_suffix(".png")
    json_path.parent.mkdir(parents=True, exist_ok=True)
    report = {
        "source": dataclasses.asdict(SourceSpec()),
        "options": opts,
        "start_fraction": START_FRACTION,
        "runtime_s": runtime,
        "cases": results,
    }
    json_path.write_text(json.dumps(report, indent=1))
    plot(results, png_path)
    summary = {"runtime_s": round(runtime, 1), "json": str(json_path), "png": str(png_path)}
    for r in results:
        summary[r["name"]] = {
            "n": r["n_particles"],
            "fill_ml": round(r["fill_ml"], 1),
            "pour_start_deg": r["pour_start_deg"],
            "half_poured_deg": r["half_poured_deg"],
            "mad_sweep": round(r["mad_sweep"], 4),
            "mad_pouring_window": round(r["mad_pouring_window"], 4),
            "model_repose_deg": r["model_repose_deg"],
            "fitted_repose_deg": r["fitted_repose_deg"],
            "mad_after_fit": round(r["mad_after_fit"], 4),
            "conserved": r["conserved"],
            "leaked": r["leaked"],
            "poured_during_ramp": r["poured_during_ramp"],
        }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
