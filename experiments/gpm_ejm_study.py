"""GPM and EJM on the paper's scene: cost per sample, and the paper's small parameter study.

    python experiments/gpm_ejm_study.py                 # everything (a few minutes on 2 cores)
    python experiments/gpm_ejm_study.py --part timing   # time and iterations per sample only
    python experiments/gpm_ejm_study.py --part gpm|ejm|ramp|dalpha [--json out.json]

Parts:
  timing  gpm, ejm, ejm-newton with their defaults on ``paper`` (full runs, as ``qpik run`` does):
          time per sample (median, p95) and iterations per sample (mean, median, p95, max); ratio to gpm.
  gpm     η × ρ0 grid (the paper's GPM parameters), plus λ (damping) and the rate form.
  ejm     ε_d × step rule × objective for the transpose iteration, and the Newton variant; runs stop at
          the first failing sample (the arc before it is what the method achieved).
  ramp    the first-sample jump with and without Seraji's ramp.
  dalpha  GPM's dependence on Δα (360 vs 720 samples), per-sample z versus the rate form.

Every figure comes from qpik.simulation.simulate and qpik.metrics.compute_metrics, the code behind
``qpik run --json``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from qpik import make_controller
from qpik.metrics import compute_metrics
from qpik.scenarios import load_scenario
from qpik.simulation import simulate


def run(scenario_name: str, controller: str, params: dict | None = None, settings: dict | None = None, **kw):
    """One run; returns (metrics dict, trajectory, wall time [s])."""
    scenario = load_scenario(scenario_name)
    if settings:
        scenario = scenario.with_settings(settings)
    c = make_controller(controller, scenario, params or {})
    t0 = time.perf_counter()
    traj = simulate(c, scenario, **kw)
    wall = time.perf_counter() - t0
    return compute_metrics(traj).to_dict(), traj, wall


def _fmt(x, spec=".3f"):
    return "—" if x is None else format(x, spec)


def part_timing(out: dict) -> None:
    print("\n== time and iterations per sample on 'paper' ==")
    print(
        f"{'controller':34s} {'wall s':>7s} {'med us':>9s} {'p95 us':>10s} {'it mean':>8s} {'it med':>7s} "
        f"{'it p95':>7s} {'it max':>7s} {'us/it':>7s}  outcome"
    )
    cases = (
        ("gpm", {}, None),
        ("ejm-newton", {}, None),
        ("ejm", {}, None),
        ("ejm-newton", {"kinematics": "pinocchio"}, None),
        ("ejm", {}, 40),
        ("ejm", {"kinematics": "pinocchio"}, 40),
    )
    rows = {}
    for name, params, steps in cases:
        m, traj, wall = run("paper", name, params, steps=steps)
        it = traj.iterations
        label = name + (f" {params}" if params else "") + (f" ({steps} samples)" if steps else "")
        r = rows[label] = {
            **{k: m[k] for k in ("step_time_median_us", "step_time_p95_us", "iterations_mean", "iterations_max")},
            "iterations_median": float(np.median(it)),
            "iterations_p95": float(np.percentile(it, 95)),
            "us_per_iteration": float(np.median(traj.step_time * 1e6 / np.maximum(it, 1))),
            "wall_s": wall,
            "success": m["success"],
            "first_failure_step": m["first_failure_step"],
            "failure_reason": m["failure_reason"],
            "arc_deg": m["arc_deg"],
            "min_clearance_links": m["min_clearance_links"],
            "min_clearance_control_points": m["min_clearance_control_points"],
        }
        outcome = "success" if m["success"] else f"fails: {m['failure_reason']}"
        print(
            f"{label:34s} {wall:7.1f} {r['step_time_median_us']:9.1f} {r['step_time_p95_us']:10.1f} "
            f"{r['iterations_mean']:8.1f} {r['iterations_median']:7.0f} {r['iterations_p95']:7.0f} "
            f"{r['iterations_max']:7d} {r['us_per_iteration']:7.1f}  {outcome}"
        )
    g = rows["gpm"]
    for label, r in rows.items():
        if label != "gpm":
            print(
                f"  {label} / gpm: median time per sample ×{r['step_time_median_us'] / g['step_time_median_us']:.1f}, "
                f"p95 ×{r['step_time_p95_us'] / g['step_time_p95_us']:.1f}"
            )
    out["timing"] = rows


def part_gpm(out: dict) -> None:
    print("\n== GPM on 'paper': η × ρ0 (per-sample z, λ = 0) ==")
    print(
        f"{'eta':>6s} {'rho0':>5s}  {'success':7s} {'arc':>6s} {'clear links':>11s} {'clear cp':>9s} "
        f"{'track max':>9s}  first failure"
    )
    rows = []
    for eta in (0.02, 0.05, 0.1, 0.2, 0.5, 1.0):
        for rho0 in (1.0, 1.5, 2.0, 3.0):
            m, _, _ = run("paper", "gpm", {"eta": eta, "rho0": rho0})
            rows.append({"eta": eta, "rho0": rho0, **{k: m[k] for k in _KEYS}})
            print(
                f"{eta:6.2f} {rho0:5.1f}  {m['success']!s:7s} {m['arc_deg']:6.0f} {m['min_clearance_links']:11.3f} "
                f"{_fmt(m['min_clearance_control_points']):>9s} {m['tracking_error_max']:9.2e}  "
                f"{m['failure_reason']}"
            )
    print("\n-- GPM defaults with damping λ and the rate form --")
    for params in ({"damping": 0.05}, {"damping": 0.5}, {"rate_form": True, "eta": 20.0}):
        m, _, _ = run("paper", "gpm", params)
        rows.append({**params, **{k: m[k] for k in _KEYS}})
        print(
            f"  {params}: success {m['success']}, arc {m['arc_deg']:.0f}, clearance {m['min_clearance_links']:.3f}, "
            f"tracking max {m['tracking_error_max']:.2e}"
        )
    m, _, _ = run("paper-g2", "gpm")
    print(
        f"  paper-g2 (negative control): success {m['success']}, first failure {m['first_failure_step']}, "
        f"arc {m['arc_deg']:.0f}°: {m['failure_reason']}"
    )
    rows.append({"scenario": "paper-g2", **{k: m[k] for k in _KEYS}})
    out["gpm"] = rows


_KEYS = (
    "success",
    "first_failure_step",
    "failure_reason",
    "arc_deg",
    "min_clearance_links",
    "min_clearance_control_points",
    "tracking_error_max",
    "closest_link",
    "iterations_mean",
    "iterations_max",
    "step_time_median_us",
)


def part_ejm(out: dict, quick: bool) -> None:
    print("\n== EJM on 'paper' (runs stop at the first failing sample) ==")
    print(
        f"{'controller':10s} {'objective':9s} {'rule':8s} {'eps_d':>6s} {'max_it':>6s} {'arc':>5s} {'clear':>7s} "
        f"{'clear cp':>8s} {'it mean':>8s} {'it max':>6s} {'wall s':>6s} {'cross':>5s}  first failure"
    )
    cases = []
    eps_values = (1e-3,) if quick else (1e-2, 1e-3, 1e-4)
    for objective in ("points", "segments"):
        for eps_d in eps_values:
            cases.append(("ejm-newton", {"objective": objective, "eps_d": eps_d}))
            cases.append(("ejm", {"objective": objective, "eps_d": eps_d}))
        cases.append(("ejm", {"objective": objective, "step_rule": "unit"}))
        cases.append(("ejm", {"objective": objective, "step_rule": "fixed", "step": 1e-4}))
        if not quick:
            cases.append(("ejm", {"objective": objective, "max_iter": 20000}))
    rows = []
    for name, params in cases:
        m, traj, wall = run("paper", name, params, stop_on_failure=True)
        full = make_controller(name, load_scenario("paper"), params).params
        crossings = m["indicators"].get("algorithmic_crossings", {}).get("max")
        flips = []
        if "det_Jext" in traj.info:
            det = traj.info["det_Jext"]
            flips = (np.nonzero(np.diff(np.sign(det)))[0] + 2).tolist()
        rows.append({"controller": name, **params, **{k: m[k] for k in _KEYS}, "wall_s": wall, "det_Jext_flips": flips})
        rule = getattr(full, "step_rule", "newton")
        print(
            f"{name:10s} {full.objective:9s} {rule:8s} {full.eps_d:6.0e} {full.max_iter:6d} {m['arc_deg']:5.0f} "
            f"{m['min_clearance_links']:7.3f} {_fmt(m['min_clearance_control_points']):>8s} "
            f"{m['iterations_mean']:8.1f} {m['iterations_max']:6d} {wall:6.1f} {_fmt(crossings, '.0f'):>5s}  "
            f"{m['failure_reason'] or 'none'}  (det J_ext sign flips at samples {flips})"
        )
    out["ejm"] = rows


def part_ramp(out: dict) -> None:
    print("\n== first-sample jump of EJM (‖Δθ(1)‖₁) with and without Seraji's ramp ==")
    rows = []
    for name in ("ejm-newton", "ejm"):
        for ramp in (0, 30, 90):
            m, traj, _ = run("paper", name, {"ramp_samples": ramp}, stop_on_failure=True)
            jump = float(traj.info["dq_l1_deg"][0])
            rows.append({"controller": name, "ramp_samples": ramp, "jump_deg": jump, **{k: m[k] for k in _KEYS}})
            print(
                f"  {name:10s} ramp {ramp:3d}: jump {jump:6.2f}°, max joint step {m['max_joint_step']:.3f} rad, "
                f"arc {m['arc_deg']:.0f}°, {m['failure_reason'] or 'no failure'}"
            )
    out["ramp"] = rows


def part_dalpha(out: dict) -> None:
    print("\n== GPM and Δα: 360 samples (1°) vs 720 samples (0.5°) ==")
    rows = []
    for params in ({}, {"rate_form": True, "eta": 20.0}):
        for samples, dt in ((360, 0.01), (720, 0.005)):
            m, _, _ = run("paper", "gpm", params, {"samples": samples, "dt": dt})
            rows.append({**params, "samples": samples, "dt": dt, **{k: m[k] for k in _KEYS}})
            print(
                f"  {params or 'per-sample z (eta 0.2)'} samples {samples} dt {dt}: success {m['success']}, "
                f"clearance {m['min_clearance_links']:.3f}, tracking max {m['tracking_error_max']:.2e}"
            )
    out["dalpha"] = rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("all", "timing", "gpm", "ejm", "ramp", "dalpha"), default="all")
    parser.add_argument("--quick", action="store_true", help="fewer EJM cases")
    parser.add_argument("--json", help="write every figure to this file")
    args = parser.parse_args()
    out: dict = {}
    parts = ("timing", "gpm", "ejm", "ramp", "dalpha") if args.part == "all" else (args.part,)
    for part in parts:
        if part == "ejm":
            part_ejm(out, args.quick)
        else:
            globals()[f"part_{part}"](out)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2, default=float)
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
