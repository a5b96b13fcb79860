"""Benchmark: the dynamic-model Kalman filter against a constant-velocity Kalman filter on the
same data, over the paper's Table 2 flight (80 s).

Plant: fpr_model's forward dynamics (eq. 23) with every mass 10 % above the filters' model,
flown closed-loop along fpr_model.trajectory's Table 2 reference by a computed-torque PD law
(eq. 27-29, K_p 7, K_d 5) on the true state (fpr_estimator.model_plant; not the cascade
controller of fpr_controller, and no drone attitude dynamics: the commanded forces are applied).
MOCAP: 200 Hz, 1 mm / 0.5 deg, 5 ms latency, 1 % drops. The CV filter is tuned on the same run
(a grid of its acceleration noise, best velocity RMSE reported). Also the filter step time
(predict + update, one measurement: wall time, and the thread's CPU time that leaves out the
waits for a CPU on a shared machine) median and p99, for the filter and, in the same run on the
same data, for the filter as first written ("model_reference": fpr_estimator/test/
kalman_reference.py, filterpy predict/update, evaluate() per step, eager prediction).

    python benchmarks/bench_estimator.py [--duration 80]
writes benchmarks/results/bench_estimator.{json,md}.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from fpr_estimator import model_plant as mp
from fpr_estimator.kalman import FilterConfig, FprKalmanFilter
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=80.0)
    args = ap.parse_args()
    desc = load_description("3dsr")
    model = FprModel(desc)
    plant_model = FprModel(mp.perturbed_description(desc, 1.1))
    traj = load_trajectory("table2", joint_names=desc.joint_names)
    plant = mp.ModelPlant(plant_model, model, lambda t: traj.sample(t).q, seed=7)
    ref = load_reference()
    filters = {"model": FprKalmanFilter(model, FilterConfig())}
    filters["model_reference"] = ref.FprKalmanFilter(model, ref.FilterConfig())
    filters["model_numerical_F"] = FprKalmanFilter(model, FilterConfig(transition="numerical"))
    cv_grid = [0.05, 0.1, 0.2, 0.5, 1.0]
    for s in cv_grid:
        filters[f"cv_{s}"] = FprKalmanFilter(
            model,
            FilterConfig(
                model_based=False,
                cv_accel_density_linear=s,
                cv_accel_density_angular=3 * s,
                cv_accel_density_joint=3 * s,
            ),
        )
    # the truth's velocity at each tick, for the lag
    v_true: list[np.ndarray] = []
    orig_advance = plant.advance

    def advance(dt: float) -> None:
        v_true.append(plant.v[0:3].copy())
        orig_advance(dt)

    plant.advance = advance
    load0 = list(os.getloadavg())
    t0 = time.perf_counter()
    traces = mp.fly(plant, filters, mp.PAPER_LIKE, args.duration)
    wall = time.perf_counter() - t0
    vt = np.array(v_true)
    rows = {}
    for name, tr in traces.items():
        r = tr.rms(t0=1.0)
        k = len(tr.t)
        r["lag_ms"] = lag_ms(tr, vt[-k:])
        r["step_us_median"] = float(np.median(tr.step_us))
        r["step_us_p99"] = float(np.percentile(tr.step_us, 99))
        r["step_cpu_us_median"] = float(np.median(tr.step_cpu_us))
        r["step_cpu_us_p99"] = float(np.percentile(tr.step_cpu_us, 99))
        r["outliers_rejected"] = int(filters[name].stats.counts["outlier"])
        rows[name] = r
    best_cv = min(
        (n for n in rows if n.startswith("cv_")), key=lambda n: rows[n]["linear_velocity_m_s"]
    )
    m, c = rows["model"], rows[best_cv]
    ratios = {
        "linear_velocity_rmse_model_over_cv": m["linear_velocity_m_s"] / c["linear_velocity_m_s"],
        "angular_velocity_rmse_model_over_cv": m["angular_velocity_rad_s"]
        / c["angular_velocity_rad_s"],
        "joint_velocity_rmse_model_over_cv": m["joint_velocity_rad_s"] / c["joint_velocity_rad_s"],
        "position_rmse_model_over_cv": m["position_m"] / c["position_m"],
        "step_median_reference_over_model": rows["model_reference"]["step_us_median"]
        / m["step_us_median"],
        "step_p99_reference_over_model": rows["model_reference"]["step_us_p99"] / m["step_us_p99"],
        "step_cpu_median_reference_over_model": rows["model_reference"]["step_cpu_us_median"]
        / m["step_cpu_us_median"],
    }
    out = {
        "benchmark": "bench_estimator",
        "flight": f"Table 2 reference, {args.duration:.0f} s, model plant with masses x1.1",
        "mocap": "200 Hz, 1 mm / 0.5 deg, 5 ms latency, 1 % drops",
        "best_cv": best_cv,
        "results": rows,
        "ratios": ratios,
        "targets": {
            "velocity_rmse_ratio_max": 0.5,
            "step_p99_us_max": 200.0,
            "velocity_ratio_met": ratios["linear_velocity_rmse_model_over_cv"] <= 0.5,
            "latency_met": m["lag_ms"] <= c["lag_ms"] + 0.1,
            "step_p99_met": m["step_us_p99"] <= 200.0,
        },
        "wall_s": wall,
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_1_5_15_at_start": load0,
        "load_average_1_5_15_at_end": list(os.getloadavg()),
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "bench_estimator.json").write_text(json.dumps(out, indent=2))
    lines = [
        "# bench_estimator",
        "",
        f"{out['flight']}; MOCAP {out['mocap']}. CV filter tuned on the same run "
        f"(best of {cv_grid}: {best_cv}).",
        "",
        "| filter | pos RMSE [mm] | rot RMSE [deg] | joint RMSE [deg] | lin vel RMSE [mm/s] | "
        "ang vel RMSE [deg/s] | joint vel RMSE [deg/s] | lag [ms] | step median [us] | "
        "step p99 [us] | step CPU median [us] | step CPU p99 [us] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['position_m'] * 1e3:.3f} | {np.degrees(r['rotation_rad']):.3f} | "
            f"{np.degrees(r['joint_rad']):.3f} | {r['linear_velocity_m_s'] * 1e3:.2f} | "
            f"{np.degrees(r['angular_velocity_rad_s']):.2f} | "
            f"{np.degrees(r['joint_velocity_rad_s']):.2f} | {r['lag_ms']:.2f} | "
            f"{r['step_us_median']:.0f} | {r['step_us_p99']:.0f} | "
            f"{r['step_cpu_us_median']:.0f} | {r['step_cpu_us_p99']:.0f} |"
        )
    la0, la1 = out["load_average_1_5_15_at_start"], out["load_average_1_5_15_at_end"]
    lines += [
        "",
        f"Machine: {out['machine']}, {out['cpus']} CPUs, load average (1/5/15 min) "
        f"{la0[0]:.1f}/{la0[1]:.1f}/{la0[2]:.1f} at the start, "
        f"{la1[0]:.1f}/{la1[1]:.1f}/{la1[2]:.1f} at the end; wall {wall:.0f} s.",
    ]
    lines += ["", "Ratios model / best CV and reference / model (same run):", ""]
    lines += [f"- {k}: {v:.3f}" for k, v in ratios.items()]
    lines += ["", f"Targets: {json.dumps(out['targets'])}", ""]
    (RESULTS / "bench_estimator.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
