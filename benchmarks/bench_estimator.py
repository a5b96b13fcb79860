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
pair chosen by linear velocity RMSE among the pairs with no more position lag than the CV
filter's (+ 0.1 ms: the issue's "at no more latency"). Flight 2 compares the tuned filters, the
defaults (FilterConfig() = config/params/estimator.yaml, chosen on fpr_sim's paper profile, not
on this plant) and the reference implementation, and times the filter step (predict + update,
one measurement: wall time, and the thread's CPU time that leaves out the waits for a CPU on a
shared machine) median and p99, in the loop and with the flight's calls replayed into a fresh
filter back to back (the filter's own cost, warm caches); "model_reference" is
fpr_estimator/test/kalman_reference.py (the filter as first written: filterpy predict/update,
evaluate() per step, eager prediction) with the same noise parameters as the defaults.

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
#: second tuning flight: the force effectiveness kappa's random walk x the disturbance density
#: (one value lower than the first flight's grid), at the first flight's white acceleration
KAPPA_GRID = [0.0003, 0.001, 0.003, 0.01, 0.03, 0.1]
KAPPA_DIST_GRID = [0.001, *MODEL_DIST_GRID]
#: the model filter's position lag may exceed the tuned CV filter's by this much [ms] (the
#: flight-2 check "latency_met" uses the same slack)
LAG_SLACK_MS = 0.1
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


#: FilterConfig's input_lag_s models the drones' attitude loop behind a command; the model plant
#: applies the commanded forces at once (set in main(): 0 for --plant model, the default for sim)
INPUT_LAG_S = FilterConfig().input_lag_s


def base_config(**kw) -> FilterConfig:
    """FilterConfig() for this run's plant (its input lag), with kw."""
    return FilterConfig(input_lag_s=INPUT_LAG_S, **kw)


def cv_config(lin: float, ang: float, joint: float) -> FilterConfig:
    return base_config(
        model_based=False,
        cv_accel_density_linear=lin,
        cv_accel_density_angular=ang,
        cv_accel_density_joint=joint,
    )


def model_config(accel: float, dist: float, kappa: float = 0.0) -> FilterConfig:
    return base_config(
        accel_density_linear=accel,
        accel_density_angular=accel,
        accel_density_joint=accel,
        disturbance_density=dist,
        force_scale_density=kappa,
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


class CallLog:
    """Records the calls model_plant.fly makes on one filter (inputs, predictions, updates,
    reads), so that they can be replayed into a fresh filter with nothing else in between."""

    def __init__(self, kf: FprKalmanFilter) -> None:
        self.calls: list[tuple] = []
        for name in ("set_input", "predict_to", "update", "estimate"):
            orig = getattr(kf, name)

            def rec(*a, _name=name, _orig=orig):
                # by reference: fly() hands every call fresh arrays (and must stay cheap: the
                # in-loop timing includes this wrapper)
                self.calls.append((_name, *a))
                return _orig(*a)

            setattr(kf, name, rec)


def isolated_step_times(
    model: FprModel,
    cfg: FilterConfig,
    log: CallLog,
    repeats: int,
    flown: FprKalmanFilter,
    cold: bool = False,
) -> dict:
    """The filter step (predict_to + update, one measurement: what fly() times) when the recorded
    calls are replayed back to back into a fresh filter, `repeats` times: the filter's own cost,
    without the plant and controller that run between its calls in the closed loop (which leave
    it cold caches: the in-loop numbers). Wall and thread CPU time [us]. `cold`: a 32 MB array is
    read before each step, so that every step starts with cold caches, as in a node process
    that shares the CPUs with the rest of the graph."""
    wall, cpu = [], []
    # read before each step when cold: larger than this machine's last-level cache
    flush = np.ones(4_000_000) if cold else None  # 32 MB
    for _ in range(repeats):
        kf = FprKalmanFilter(model, cfg)
        calls = log.calls
        i = 0
        while i < len(calls):
            c = calls[i]
            if c[0] == "predict_to" and i + 1 < len(calls) and calls[i + 1][0] == "update":
                u = calls[i + 1]
                if cold:
                    flush.sum()
                c0 = time.thread_time()
                t0 = time.perf_counter()
                kf.predict_to(c[1])
                kf.update(*u[1:])
                wall.append((time.perf_counter() - t0) * 1e6)
                cpu.append((time.thread_time() - c0) * 1e6)
                i += 2
                continue
            getattr(kf, c[0])(*c[1:])
            i += 1
        # the same work as in the flight: the replayed filter ends where the flown one did
        if not (np.array_equal(kf.q, flown.q) and np.array_equal(kf.P, flown.P)):
            raise RuntimeError("the replayed filter diverged from the flown one")
    w, c = np.array(wall), np.array(cpu)
    return {
        "repeats": repeats,
        "steps": int(w.size),
        "step_us_median": float(np.median(w)),
        "step_us_p99": float(np.percentile(w, 99)),
        "step_cpu_us_median": float(np.median(c)),
        "step_cpu_us_p99": float(np.percentile(c, 99)),
    }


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
    # the target is two-sided (velocity RMSE ratio "at no more latency"): the best
    # linear velocity RMSE among the pairs whose position lag is no more than the CV filter's
    # (its linear winner's, the others at the base value, on this flight), + LAG_SLACK_MS
    cv_lin = dict.fromkeys(GROUPS, CV_BASE) | {"linear": cv["linear"]}
    cv_lag = rows["cv_" + "_".join(f"{cv_lin[k]:g}" for k in GROUPS)]["lag_ms"]
    pairs = [(a, b) for a in MODEL_ACCEL_GRID for b in MODEL_DIST_GRID]

    def row(ab):
        return rows[f"model_{ab[0]:g}_{ab[1]:g}"]

    unconstrained = min(pairs, key=lambda ab: row(ab)["linear_velocity_m_s"])
    allowed = [ab for ab in pairs if row(ab)["lag_ms"] <= cv_lag + LAG_SLACK_MS]
    best = min(allowed or pairs, key=lambda ab: row(ab)["linear_velocity_m_s"])
    summary["model"] = {
        "selection": "best linear velocity RMSE with lag <= the CV filter's + "
        f"{LAG_SLACK_MS} ms ({cv_lag:.3f} ms)"
        if allowed
        else "no pair within the CV filter's lag: best linear velocity RMSE",
        "cv_lag_ms": cv_lag,
        "unconstrained_best": {
            "accel_density": unconstrained[0],
            "disturbance_density": unconstrained[1],
            "lag_ms": row(unconstrained)["lag_ms"],
            "linear_velocity_m_s": row(unconstrained)["linear_velocity_m_s"],
        },
        "lag_ms_grid": {f"{a:g}_{b:g}": row((a, b))["lag_ms"] for a, b in pairs},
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
    summary["cv_lag_ms"] = cv_lag
    summary["cv_best_rmse"] = {
        g: summary["cv"][g]["rmse_per_grid_value"][str(cv[g])] for g in GROUPS
    }
    return cv, {"accel": best[0], "dist": best[1]}, summary


def tune_force_scale(args, desc, model, traj, accel: float, tuning: dict) -> tuple[dict, dict]:
    """Flight 1b: kappa x disturbance at the tuned white acceleration. Chosen by the worst
    group's velocity RMSE over the CV filter's best for that group (the target holds per group),
    among the pairs whose lag is within the CV filter's + LAG_SLACK_MS."""
    filters = {
        f"k_{k:g}_{b:g}": FprKalmanFilter(model, model_config(accel, b, k))
        for k in KAPPA_GRID
        for b in KAPPA_DIST_GRID
    }
    traces, vt, wall = flight(args, desc, model, traj, filters)
    rows = rms_rows(traces, filters, vt)
    cv_best = tuning["cv_best_rmse"]

    def worst(name: str) -> float:
        return max(rows[name][metric] / cv_best[g] for g, metric in GROUPS.items())

    pairs = [(k, b) for k in KAPPA_GRID for b in KAPPA_DIST_GRID]
    allowed = [
        kb
        for kb in pairs
        if rows[f"k_{kb[0]:g}_{kb[1]:g}"]["lag_ms"] <= tuning["cv_lag_ms"] + LAG_SLACK_MS
    ]
    best = min(allowed or pairs, key=lambda kb: worst(f"k_{kb[0]:g}_{kb[1]:g}"))
    summary = {
        "wall_s": wall,
        "accel_density": accel,
        "force_scale_density": best[0],
        "disturbance_density": best[1],
        "kappa_bracketed": KAPPA_GRID[0] < best[0] < KAPPA_GRID[-1],
        "disturbance_bracketed": KAPPA_DIST_GRID[0] < best[1] < KAPPA_DIST_GRID[-1],
        "selection": "lowest worst-group velocity RMSE / CV best, lag <= the CV filter's + "
        f"{LAG_SLACK_MS} ms" + ("" if allowed else " (no pair within: unconstrained)"),
        "worst_group_ratio_grid": {f"{k:g}_{b:g}": worst(f"k_{k:g}_{b:g}") for k, b in pairs},
        "final_force_scale": {name: float(kf.force_scale) for name, kf in filters.items()},
    }
    return {"accel": accel, "dist": best[1], "kappa": best[0]}, summary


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
    global INPUT_LAG_S
    if args.plant == "model":
        INPUT_LAG_S = 0.0
    desc = load_description("3dsr")
    model = FprModel(desc)
    traj = load_trajectory("table2", joint_names=desc.joint_names)
    load0 = list(os.getloadavg())
    cv, mb, tuning = tune(args, desc, model, traj)
    mk, tuning_k = tune_force_scale(args, desc, model, traj, mb["accel"], tuning)
    ref = load_reference()
    defaults = base_config()
    filters = {
        "model": FprKalmanFilter(model, defaults),
        "model_tuned": FprKalmanFilter(model, model_config(mb["accel"], mb["dist"])),
        "model_tuned_kappa": FprKalmanFilter(
            model, model_config(mk["accel"], mk["dist"], mk["kappa"])
        ),
        "model_reference": ref.FprKalmanFilter(model, reference_config(ref, defaults)),
        "model_numerical_F": FprKalmanFilter(
            model, dataclasses.replace(defaults, transition="numerical")
        ),
        "cv_tuned": FprKalmanFilter(model, cv_config(cv["linear"], cv["angular"], cv["joint"])),
    }
    log = CallLog(filters["model"])
    log_k = CallLog(filters["model_tuned_kappa"])
    traces, vt, wall = flight(args, desc, model, traj, filters)
    rows = rms_rows(traces, filters, vt)
    c = rows["cv_tuned"]
    isolated = isolated_step_times(model, defaults, log, repeats=3, flown=filters["model"])
    isolated_cold = isolated_step_times(
        model, defaults, log, repeats=1, flown=filters["model"], cold=True
    )
    isolated_k = isolated_step_times(
        model,
        model_config(mk["accel"], mk["dist"], mk["kappa"]),
        log_k,
        repeats=3,
        flown=filters["model_tuned_kappa"],
    )

    def vel_ratios(m: dict) -> dict:
        return {
            f"{g}_velocity_rmse_over_cv": m[metric] / c[metric] for g, metric in GROUPS.items()
        } | {"position_rmse_over_cv": m["position_m"] / c["position_m"]}

    m, mt, r = rows["model"], rows["model_tuned"], rows["model_reference"]
    mtk = rows["model_tuned_kappa"]
    ratios = {
        "model_tuned_over_cv_tuned": vel_ratios(mt),
        "model_tuned_kappa_over_cv_tuned": vel_ratios(mtk),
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
        "tuning_force_scale": tuning_k,
        "cv_tuned_densities": cv,
        "model_tuned_densities": mb,
        "model_tuned_kappa_densities": mk,
        "model_tuned_kappa_final_force_scale": float(filters["model_tuned_kappa"].force_scale),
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
            # per velocity group (linear, angular, joint) and all of them together
            "velocity_ratio_met_tuned": {
                g: ratios["model_tuned_over_cv_tuned"][f"{g}_velocity_rmse_over_cv"] <= 0.5
                for g in GROUPS
            },
            "velocity_ratio_met_defaults": {
                g: ratios["model_defaults_over_cv_tuned"][f"{g}_velocity_rmse_over_cv"] <= 0.5
                for g in GROUPS
            },
            "velocity_ratio_met_tuned_all_groups": all(
                ratios["model_tuned_over_cv_tuned"][f"{g}_velocity_rmse_over_cv"] <= 0.5
                for g in GROUPS
            ),
            "velocity_ratio_met_tuned_kappa": {
                g: ratios["model_tuned_kappa_over_cv_tuned"][f"{g}_velocity_rmse_over_cv"] <= 0.5
                for g in GROUPS
            },
            "latency_met": mt["lag_ms"] <= c["lag_ms"] + LAG_SLACK_MS,
            "latency_met_kappa": mtk["lag_ms"] <= c["lag_ms"] + LAG_SLACK_MS,
            "step_p99_met_wall": m["step_us_p99"] <= 200.0,
            "step_p99_met_cpu": m["step_cpu_us_p99"] <= 200.0,
            "step_p99_met_isolated_wall": isolated["step_us_p99"] <= 200.0,
            "step_p99_met_isolated_cpu": isolated["step_cpu_us_p99"] <= 200.0,
            "step_p99_met_isolated_kappa_wall": isolated_k["step_us_p99"] <= 200.0,
        },
        "model_step_isolated": isolated,
        "model_step_isolated_cold_caches": isolated_cold,
        "model_tuned_kappa_step_isolated": isolated_k,
        "wall_s": {
            "tuning_flight": tuning["wall_s"],
            "tuning_flight_force_scale": tuning_k["wall_s"],
            "comparison_flight": wall,
        },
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
        f"{MODEL_ACCEL_GRID} x disturbance {MODEL_DIST_GRID}, {tm['selection']}: "
        f"accel {tm['accel_density']:g} "
        f"({'bracketed' if tm['accel_bracketed'] else 'at an edge'}), disturbance "
        f"{tm['disturbance_density']:g} "
        f"({'bracketed' if tm['disturbance_bracketed'] else 'at an edge'}). "
        f"(Unconstrained best: accel {tm['unconstrained_best']['accel_density']:g}, "
        f"disturbance {tm['unconstrained_best']['disturbance_density']:g}, lag "
        f"{tm['unconstrained_best']['lag_ms']:.2f} ms.) "
        f"`model_tuned_kappa`: with the force effectiveness state (a second tuning flight, "
        f"kappa {KAPPA_GRID} x disturbance {KAPPA_DIST_GRID} at accel "
        f"{mk['accel']:g}, {tuning_k['selection']}): kappa {mk['kappa']:g} "
        f"({'bracketed' if tuning_k['kappa_bracketed'] else 'at an edge'}), disturbance "
        f"{mk['dist']:g} ({'bracketed' if tuning_k['disturbance_bracketed'] else 'at an edge'})"
        f"; its kappa at the end of the flight "
        f"{out['model_tuned_kappa_final_force_scale']:.4f} (plant masses x{args.mass_scale:g}). "
        f"`model` = the defaults (FilterConfig() = config/params/estimator.yaml, input_lag_s "
        f"{INPUT_LAG_S:g} for this plant: "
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
        f"{tuning['wall_s']:.0f} + {tuning_k['wall_s']:.0f} s (tuning) + {wall:.0f} s "
        "(comparison).",
        "",
        "Ratios (same run):",
        "",
    ]
    for k, v in ratios.items():
        if isinstance(v, dict):
            lines.append(f"- {k}: " + ", ".join(f"{kk} {vv:.3f}" for kk, vv in v.items()))
        else:
            lines.append(f"- {k}: {v:.3f}")
    lines += [
        "",
        f"`model` filter step replayed in isolation (the flight's calls to it, back to back into "
        f"a fresh filter, {isolated['repeats']} times, {isolated['steps']} steps; in the loop "
        "above the plant and controller run between its calls): median "
        f"{isolated['step_us_median']:.0f} us, p99 {isolated['step_us_p99']:.0f} us (CPU "
        f"{isolated['step_cpu_us_median']:.0f} / {isolated['step_cpu_us_p99']:.0f} us). "
        "The same with a 32 MB read before each step (cold caches, as in a node that shares the "
        f"CPUs with the graph): median {isolated_cold['step_us_median']:.0f} us, p99 "
        f"{isolated_cold['step_us_p99']:.0f} us (CPU {isolated_cold['step_cpu_us_median']:.0f} / "
        f"{isolated_cold['step_cpu_us_p99']:.0f} us). `model_tuned_kappa` replayed the same way: "
        f"median {isolated_k['step_us_median']:.0f} us, p99 {isolated_k['step_us_p99']:.0f} us "
        f"(CPU {isolated_k['step_cpu_us_median']:.0f} / {isolated_k['step_cpu_us_p99']:.0f} us).",
    ]
    lines += ["", f"Targets: {json.dumps(out['targets'])}", ""]
    (RESULTS / f"{stem}.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
