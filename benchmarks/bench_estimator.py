"""Benchmark: the dynamic-model Kalman filter against a constant-velocity Kalman filter on the
same data, over the paper's Table 2 flight (80 s).

Plant (default `--plant model`): fpr_model's forward dynamics (eq. 23) with every mass 10 % above
the filters' model (`--mass-scale`), flown closed-loop along fpr_model.trajectory's Table 2
reference by a computed-torque PD law (eq. 27-29, K_p 7, K_d 5) on the true state
(fpr_estimator.model_plant; no drone attitude dynamics: the commanded forces are applied).
`--plant sim`: fpr_sim (MuJoCo, emulated autopilots) with a realism profile (`--realism paper`:
gusts, per-body mass errors, drone CoM offsets, motor lag, prop wash), flown by fpr_controller's
cascade controller on the true state. MOCAP (both): 200 Hz, 1 mm / 0.5 deg, 5 ms latency, 1 %
drops, emulated on the true configuration.

Both filters are tuned on the same run (flight 1, the same data as flight 2: the plant and its
MOCAP noise do not depend on the filters): the CV filter's acceleration density per group
(linear, angular, joint; one group varied at a time, the others at the grid's middle value), the
model filter's white-acceleration density (one value for all groups) and disturbance density,
both on a grid whose winner is reported with whether it is bracketed (not at an edge of the
grid). The CV filter gets the better deal: each group's best, where the model filter gets one
pair chosen by linear velocity RMSE. Flight 2 compares the tuned filters, the defaults
(FilterConfig() = config/params/estimator.yaml, chosen on fpr_sim's paper profile, not on this
plant) and the reference implementation, and times the filter step (predict + update, one
measurement: wall time, and the thread's CPU time that leaves out the waits for a CPU on a
shared machine) median and p99; "model_reference" is fpr_estimator/test/kalman_reference.py
(the filter as first written: filterpy predict/update, evaluate() per step, eager prediction)
with the same noise parameters as the defaults.

    python benchmarks/bench_estimator.py [--duration 80] [--plant model|sim] [--seed 7]
        [--mass-scale 1.1] [--realism paper] [--tag NAME]
writes benchmarks/results/bench_estimator[_NAME].{json,md}.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from fpr_estimator import model_plant as mp
from fpr_estimator.kalman import FilterConfig, FprKalmanFilter, drone_forces_from_commands
from fpr_model.description import load_description
from fpr_model.model import FprModel
from fpr_model.trajectory import load_trajectory

RESULTS = Path(__file__).resolve().parent / "results"
REFERENCE = Path(__file__).resolve().parents[1] / "fpr_estimator" / "test" / "kalman_reference.py"


def load_reference():
    """The filter as first written, kept as the tests' oracle."""
    spec = importlib.util.spec_from_file_location("fpr_estimator_kalman_reference", REFERENCE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def lag_ms(tr: mp.Trace, v_true: np.ndarray) -> float:
    """Position lag [ms]: the time shift that best explains the position error along the
    velocity, -sum(e . v) / sum(|v|^2)."""
    e = tr.q_err[:, 0:3]
    return float(-np.sum(e * v_true) / np.sum(v_true * v_true) * 1e3)


#: CV acceleration densities tried per group [m/s^2/sqrt(Hz) | rad/s^2/sqrt(Hz)]: factor ~1.7
#: apart; the other groups stay at the middle value while one group is varied (the groups are
#: decoupled in the CV filter but for the shared innovation gate)
CV_GRID = [0.01, 0.02, 0.035, 0.06, 0.1, 0.17, 0.3, 0.5]
CV_BASE = 0.06
#: model filter: white acceleration density (all groups) x disturbance random walk density
MODEL_ACCEL_GRID = [0.001, 0.004, 0.016, 0.064]
MODEL_DIST_GRID = [0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0]
GROUPS = {
    "linear": "linear_velocity_m_s",
    "angular": "angular_velocity_rad_s",
    "joint": "joint_velocity_rad_s",
}


class SimPlant:
    """fpr_sim behind ModelPlant's interface for model_plant.fly: the cascade controller
    (fpr_controller, paper gains) on the true state, MOCAP emulated like ModelPlant.measure on the
    sim's true configuration; the sim's realism effects are the unmodelled forces."""

    def __init__(self, desc, model: FprModel, traj, realism: str, seed: int):
        from fpr_controller.cascade import CascadeController, default_config
        from fpr_sim.core import Simulator, hover_commands
        from fpr_sim.realism import load_realism

        self.sim = Simulator(desc, profile=load_realism(realism), seed=seed)
        self.pm = model
        q0 = traj.sample(traj.start_s).q
        self.sim.reset(q0, [a for _, a in hover_commands(model, q0)], on_stand=False)
        self.ctrl = CascadeController(model, traj, default_config(model.n_q))
        self.rng = np.random.default_rng(seed + 1000)
        self._t0 = self.sim.time_s
        self.ctrl.set_state(0.0, q0, np.zeros(model.n_q))
        self.ctrl.start(0.0)
        self._sync()

    def _sync(self) -> None:
        self.t = self.sim.time_s - self._t0
        self.q = self.sim.configuration()
        self.v = self.sim.velocity()

    def control(self) -> np.ndarray:
        self.ctrl.set_state(self.t, self.q, self.v, stamp_s=self.t)
        out = self.ctrl.step(self.t)
        for i in range(len(out.thrust_n)):
            self.sim.set_command(i, float(out.thrust_n[i]), out.attitude_xyzw[i])
        return drone_forces_from_commands(out.thrust_n, out.attitude_xyzw)

    def advance(self, dt: float) -> None:
        if abs(dt - self.sim.cfg.control_period_s) > 1e-9:
            raise ValueError(f"SimPlant steps one control period, not {dt} s")
        self.sim.step_control_period()
        self._sync()

    measure = mp.ModelPlant.measure


def cv_config(lin: float, ang: float, joint: float) -> FilterConfig:
    return FilterConfig(
        model_based=False,
        cv_accel_density_linear=lin,
        cv_accel_density_angular=ang,
        cv_accel_density_joint=joint,
    )


def model_config(accel: float, dist: float) -> FilterConfig:
    return FilterConfig(
        accel_density_linear=accel,
        accel_density_angular=accel,
        accel_density_joint=accel,
        disturbance_density=dist,
    )


def flight(args, desc, model, traj, filters: dict) -> tuple[dict, np.ndarray, float]:
    """One closed-loop flight of a fresh plant (same seed: same data) with these filters."""
    if args.plant == "sim":
        plant = SimPlant(desc, model, traj, args.realism, args.seed)
    else:
        plant_model = FprModel(mp.perturbed_description(desc, args.mass_scale))
        plant = mp.ModelPlant(plant_model, model, lambda t: traj.sample(t).q, seed=args.seed)
    v_true: list[np.ndarray] = []
    orig_advance = plant.advance

    def advance(dt: float) -> None:
        v_true.append(plant.v[0:3].copy())
        orig_advance(dt)

    plant.advance = advance
    t0 = time.perf_counter()
    traces = mp.fly(plant, filters, mp.PAPER_LIKE, args.duration)
    return traces, np.array(v_true), time.perf_counter() - t0


def rms_rows(traces: dict, filters: dict, vt: np.ndarray) -> dict:
    rows = {}
    for name, tr in traces.items():
        r = tr.rms(t0=1.0)
        r["lag_ms"] = lag_ms(tr, vt[-len(tr.t) :])
        r["step_us_median"] = float(np.median(tr.step_us))
        r["step_us_p99"] = float(np.percentile(tr.step_us, 99))
        r["step_cpu_us_median"] = float(np.median(tr.step_cpu_us))
        r["step_cpu_us_p99"] = float(np.percentile(tr.step_cpu_us, 99))
        r["outliers_rejected"] = int(filters[name].stats.counts["outlier"])
        r["reinitialized"] = int(filters[name].stats.counts["reinitialized"])
        rows[name] = r
    return rows


def tune(args, desc, model, traj) -> tuple[dict, dict, dict]:
    """Flight 1: the grids. Returns the CV densities per group, the model's (accel, dist) and a
    summary of the winners (value, bracketed, RMSE)."""
    filters = {}
    for g in GROUPS:
        for s in CV_GRID:
            d = dict.fromkeys(GROUPS, CV_BASE)
            d[g] = s
            key = "cv_" + "_".join(f"{d[k]:g}" for k in GROUPS)
            filters[key] = FprKalmanFilter(model, cv_config(*d.values()))
    for a in MODEL_ACCEL_GRID:
        for b in MODEL_DIST_GRID:
            filters[f"model_{a:g}_{b:g}"] = FprKalmanFilter(model, model_config(a, b))
    traces, vt, wall = flight(args, desc, model, traj, filters)
    rows = rms_rows(traces, filters, vt)
    cv, summary = {}, {"wall_s": wall, "cv": {}, "model": {}}
    for i, (g, metric) in enumerate(GROUPS.items()):
        vals = []
        for s in CV_GRID:
            d = dict.fromkeys(GROUPS, CV_BASE)
            d[g] = s
            vals.append(rows["cv_" + "_".join(f"{d[k]:g}" for k in GROUPS)][metric])
        k = int(np.argmin(vals))
        cv[g] = CV_GRID[k]
        summary["cv"][g] = {
            "density": CV_GRID[k],
            "bracketed": 0 < k < len(CV_GRID) - 1,
            "rmse_per_grid_value": dict(zip(map(str, CV_GRID), vals, strict=True)),
        }
        del i
    best = min(
        ((a, b) for a in MODEL_ACCEL_GRID for b in MODEL_DIST_GRID),
        key=lambda ab: rows[f"model_{ab[0]:g}_{ab[1]:g}"]["linear_velocity_m_s"],
    )
    summary["model"] = {
        "accel_density": best[0],
        "disturbance_density": best[1],
        "accel_bracketed": MODEL_ACCEL_GRID[0] < best[0] < MODEL_ACCEL_GRID[-1],
        "disturbance_bracketed": MODEL_DIST_GRID[0] < best[1] < MODEL_DIST_GRID[-1],
        "linear_velocity_rmse_grid": {
            f"{a:g}_{b:g}": rows[f"model_{a:g}_{b:g}"]["linear_velocity_m_s"]
            for a in MODEL_ACCEL_GRID
            for b in MODEL_DIST_GRID
        },
    }
    return cv, {"accel": best[0], "dist": best[1]}, summary


def reference_config(ref, cfg: FilterConfig):
    """The reference filter with the same parameters (the fields it has)."""
    names = {f.name for f in dataclasses.fields(ref.FilterConfig)}
    return ref.FilterConfig(**{k: v for k, v in dataclasses.asdict(cfg).items() if k in names})


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=80.0)
    ap.add_argument("--plant", choices=("model", "sim"), default="model")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--mass-scale", type=float, default=1.1)
    ap.add_argument("--realism", default="paper")
    ap.add_argument("--tag", default="", help="results file suffix (default: none)")
    args = ap.parse_args()
    desc = load_description("3dsr")
    model = FprModel(desc)
    traj = load_trajectory("table2", joint_names=desc.joint_names)
    load0 = list(os.getloadavg())
    cv, mb, tuning = tune(args, desc, model, traj)
    ref = load_reference()
    defaults = FilterConfig()
    filters = {
        "model": FprKalmanFilter(model, defaults),
        "model_tuned": FprKalmanFilter(model, model_config(mb["accel"], mb["dist"])),
        "model_reference": ref.FprKalmanFilter(model, reference_config(ref, defaults)),
        "model_numerical_F": FprKalmanFilter(
            model, dataclasses.replace(defaults, transition="numerical")
        ),
        "cv_tuned": FprKalmanFilter(model, cv_config(cv["linear"], cv["angular"], cv["joint"])),
    }
    traces, vt, wall = flight(args, desc, model, traj, filters)
    rows = rms_rows(traces, filters, vt)
    c = rows["cv_tuned"]

    def vel_ratios(m: dict) -> dict:
        return {
            f"{g}_velocity_rmse_over_cv": m[metric] / c[metric] for g, metric in GROUPS.items()
        } | {"position_rmse_over_cv": m["position_m"] / c["position_m"]}

    m, mt, r = rows["model"], rows["model_tuned"], rows["model_reference"]
    ratios = {
        "model_tuned_over_cv_tuned": vel_ratios(mt),
        "model_defaults_over_cv_tuned": vel_ratios(m),
        "step_cpu_median_reference_over_model": r["step_cpu_us_median"] / m["step_cpu_us_median"],
        "step_median_reference_over_model": r["step_us_median"] / m["step_us_median"],
    }
    if args.plant == "sim":
        flight_txt = f"Table 2 reference, {args.duration:.0f} s, fpr_sim realism {args.realism!r}"
    else:
        flight_txt = (
            f"Table 2 reference, {args.duration:.0f} s, model plant with masses "
            f"x{args.mass_scale:g}"
        )
    out = {
        "benchmark": "bench_estimator",
        "command": "python benchmarks/bench_estimator.py " + " ".join(sys.argv[1:]),
        "flight": f"{flight_txt}, seed {args.seed}",
        "mocap": "200 Hz, 1 mm / 0.5 deg, 5 ms latency, 1 % drops",
        "tuning": tuning,
        "cv_tuned_densities": cv,
        "model_tuned_densities": mb,
        "defaults": {
            k: getattr(defaults, k)
            for k in (
                "accel_density_linear",
                "accel_density_angular",
                "accel_density_joint",
                "disturbance_density",
            )
        },
        "results": rows,
        "ratios": ratios,
        "targets": {
            "velocity_rmse_ratio_max": 0.5,
            "step_p99_us_max": 200.0,
            "velocity_ratio_met_tuned": ratios["model_tuned_over_cv_tuned"][
                "linear_velocity_rmse_over_cv"
            ]
            <= 0.5,
            "velocity_ratio_met_defaults": ratios["model_defaults_over_cv_tuned"][
                "linear_velocity_rmse_over_cv"
            ]
            <= 0.5,
            "latency_met": mt["lag_ms"] <= c["lag_ms"] + 0.1,
            "step_p99_met_wall": m["step_us_p99"] <= 200.0,
            "step_p99_met_cpu": m["step_cpu_us_p99"] <= 200.0,
        },
        "wall_s": {"tuning_flight": tuning["wall_s"], "comparison_flight": wall},
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_1_5_15_at_start": load0,
        "load_average_1_5_15_at_end": list(os.getloadavg()),
    }
    RESULTS.mkdir(exist_ok=True)
    stem = "bench_estimator" + (f"_{args.tag}" if args.tag else "")
    (RESULTS / f"{stem}.json").write_text(json.dumps(out, indent=2))
    tm = tuning["model"]
    cv_txt = ", ".join(
        f"{g} {v['density']:g} ({'bracketed' if v['bracketed'] else 'AT AN EDGE'})"
        for g, v in tuning["cv"].items()
    )
    lines = [
        f"# {stem}",
        "",
        f"`{out['command']}`",
        "",
        f"{out['flight']}; MOCAP {out['mocap']}.",
        "",
        f"Tuned on the same data (flight 1): CV acceleration densities per group from "
        f"{CV_GRID} (others at {CV_BASE}): {cv_txt}. Model filter, white acceleration "
        f"{MODEL_ACCEL_GRID} x disturbance {MODEL_DIST_GRID}, best linear velocity RMSE: "
        f"accel {tm['accel_density']:g} "
        f"({'bracketed' if tm['accel_bracketed'] else 'at an edge'}), disturbance "
        f"{tm['disturbance_density']:g} "
        f"({'bracketed' if tm['disturbance_bracketed'] else 'at an edge'}). "
        f"`model` = the defaults (FilterConfig() = config/params/estimator.yaml: "
        f"{out['defaults']}), chosen on fpr_sim's paper profile, not on this data.",
        "",
        "| filter | pos RMSE [mm] | rot RMSE [deg] | joint RMSE [deg] | lin vel RMSE [mm/s] | "
        "ang vel RMSE [deg/s] | joint vel RMSE [deg/s] | lag [ms] | outliers | "
        "step median [us] | step p99 [us] | step CPU median [us] | step CPU p99 [us] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['position_m'] * 1e3:.3f} | {np.degrees(r['rotation_rad']):.3f} | "
            f"{np.degrees(r['joint_rad']):.3f} | {r['linear_velocity_m_s'] * 1e3:.2f} | "
            f"{np.degrees(r['angular_velocity_rad_s']):.2f} | "
            f"{np.degrees(r['joint_velocity_rad_s']):.2f} | {r['lag_ms']:.2f} | "
            f"{r['outliers_rejected']} | "
            f"{r['step_us_median']:.0f} | {r['step_us_p99']:.0f} | "
            f"{r['step_cpu_us_median']:.0f} | {r['step_cpu_us_p99']:.0f} |"
        )
    la0, la1 = out["load_average_1_5_15_at_start"], out["load_average_1_5_15_at_end"]
    lines += [
        "",
        f"Machine: {out['machine']}, {out['cpus']} CPUs, load average (1/5/15 min) "
        f"{la0[0]:.1f}/{la0[1]:.1f}/{la0[2]:.1f} at the start, "
        f"{la1[0]:.1f}/{la1[1]:.1f}/{la1[2]:.1f} at the end; wall "
        f"{tuning['wall_s']:.0f} s (tuning) + {wall:.0f} s (comparison).",
        "",
        "Ratios (same run):",
        "",
    ]
    for k, v in ratios.items():
        if isinstance(v, dict):
            lines.append(f"- {k}: " + ", ".join(f"{kk} {vv:.3f}" for kk, vv in v.items()))
        else:
            lines.append(f"- {k}: {v:.3f}")
    lines += ["", f"Targets: {json.dumps(out['targets'])}", ""]
    (RESULTS / f"{stem}.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
