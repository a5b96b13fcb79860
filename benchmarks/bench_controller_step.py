"""Controller step: estimated state in -> all drone commands out (model included).

    python benchmarks/bench_controller_step.py [--steps 10000]

Measures CascadeController.set_state + step (validation, trajectory sample, PID, the model terms
M alpha_dv + c, J, xi (fpr_model.control_terms), singular-J guard, eq. 29, block 3 with limits)
on the 3-DSR along Table 2 (a different state each step), also as thread CPU time, and side by
side in the same run: a straightforward version of the same step (FprModel.evaluate, inverse
dynamics via np.linalg.pinv(J^T), eq. 33 written out per drone, no checks), plus the parts
(evaluate, control_terms, trajectory sample, block 3). Writes
benchmarks/results/bench_controller_step.json and .md.
Target: p99 <= 150 us (headroom for >= 1 kHz; the paper's outer loop ran at 50 Hz).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, stats_us, time_calls, timing_table, write_results  # noqa: E402
from fpr_controller.blocks import drone_setpoints, error_vector, heading_vectors  # noqa: E402
from fpr_controller.config import default_config  # noqa: E402
from fpr_controller.laws.cascade import CascadeController  # noqa: E402
from fpr_model.control_terms import control_terms  # noqa: E402
from fpr_model.description import load_description  # noqa: E402
from fpr_model.model import FprModel  # noqa: E402
from fpr_model.trajectory import load_trajectory  # noqa: E402


def naive_step(model, traj, gains, q, v, t, integral, dt):
    """The same law written plainly: pinv for eq. 29, eq. 33 as printed, no guards."""
    ref = traj.sample(t)
    ev = model.evaluate(q, v)
    e = error_vector(ref.q, q)
    integral += e * dt
    a = ref.dv + gains.kd * (ref.v - v) + gains.kp * e + gains.ki * integral
    f = np.linalg.pinv(ev.J.T) @ (ev.M @ a + ev.c)
    x_des = heading_vectors(ev.xi, q[0:3], 0.0)
    out = []
    for i in range(model.n):
        fi = f[3 * i : 3 * i + 3]
        z = fi / np.linalg.norm(fi)
        x = x_des[i] - (x_des[i] @ z) * z
        x /= np.linalg.norm(x)
        R = np.column_stack((x, np.cross(z, x), z))
        tr = np.trace(R)
        s = 2.0 * math.sqrt(tr + 1.0)
        h = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1], tr + 1.0]) / s
        out.append((min(np.linalg.norm(fi), 18.0), h))
    return out


def cpu_time_calls(fn, n: int, warmup: int = 200) -> np.ndarray:
    """CPU time of this thread per call [us] (CLOCK_THREAD_CPUTIME_ID): the step's own cost,
    without the time the scheduler gives other processes on this shared machine."""
    return time_calls(fn, n, warmup, clock=time.thread_time_ns)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10000)
    args = ap.parse_args()
    n = max(args.steps, 10000)
    model = FprModel(load_description("3dsr"))
    traj = load_trajectory("table2", model.joint_names)
    cfg = default_config(model.n_q)
    ctrl = CascadeController(model, traj, cfg)
    rng = np.random.default_rng(0)
    # states near the reference along Table 2 (perturbed), precomputed
    m = 2000
    times = np.linspace(0.0, 80.0, m)
    states = []
    for t in times:
        s = traj.sample(t)
        dq = rng.normal(0.0, 0.02, model.n_q)
        states.append((model.integrate(s.q, dq, 1.0), s.v + rng.normal(0.0, 0.05, model.n_q)))
    ctrl.set_state(0.0, *states[0])
    ctrl.start(0.0)
    k = [0]
    dt = 0.005

    def step():
        i = k[0] % m
        now = times[i]
        k[0] += 1
        q, v = states[i]
        ctrl.set_state(now, q, v)
        return ctrl.step(now)

    # the clock must stay monotone for the controller: restart per pass over the states
    def ours():
        if k[0] % m == 0:
            ctrl.reset()
            ctrl.start(0.0)
        return step()

    integral = np.zeros(model.n_q)
    kn = [0]

    def naive():
        i = kn[0] % m
        kn[0] += 1
        q, v = states[i]
        return naive_step(model, traj, cfg.gains, q, v, times[i], integral, dt)

    def evaluate_only():
        q, v = states[kn[0] % m]
        kn[0] += 1
        return model.evaluate(q, v)

    dv0 = np.zeros(model.n_q)

    def control_terms_only():
        q, v = states[kn[0] % m]
        kn[0] += 1
        return control_terms(model, q, v, dv0)

    def sample_only():
        kn[0] += 1
        return traj.sample(times[kn[0] % m])

    f0 = model.hover_forces(states[0][0])
    xd = heading_vectors(model.tip_positions(states[0][0]), states[0][0][0:3], 0.0)

    def block3_only():
        return drone_setpoints(f0, xd, model.min_thrust_n, model.max_thrust_n)

    load_before = os.getloadavg()[0]
    res = {
        "controller_step": stats_us(time_calls(ours, n)),
        "controller_step_thread_cpu": stats_us(cpu_time_calls(ours, n)),
        "naive_step_pinv_eq33": stats_us(time_calls(naive, n)),
        "model_evaluate": stats_us(time_calls(evaluate_only, n)),
        "model_control_terms": stats_us(time_calls(control_terms_only, n)),
        "trajectory_sample": stats_us(time_calls(sample_only, n)),
        "block3_setpoints": stats_us(time_calls(block3_only, n)),
    }
    out = ctrl.step(times[(k[0] - 1) % m])
    assert np.all(np.isfinite(out.thrust_n))
    ratio_med = res["controller_step"]["median_us"] / res["naive_step_pinv_eq33"]["median_us"]
    ratio_p99 = res["controller_step"]["p99_us"] / res["naive_step_pinv_eq33"]["p99_us"]
    data = {
        "benchmark": "bench_controller_step",
        "robot": "3dsr",
        "trajectory": "table2",
        "machine": machine(),
        "results": res,
        "ratio_ours_over_naive": {"median": ratio_med, "p99": ratio_p99},
        "load_avg_1min_before": load_before,
        "target_p99_us": 150.0,
        "meets_target": res["controller_step"]["p99_us"] <= 150.0,
    }
    lines = [
        "# Controller step (3-DSR, Table 2): state in -> 3 drone commands out",
        "",
        f"{n} calls each, same run; load avg {load_before:.2f} before, "
        f"{data['machine']['load_avg_1min']:.2f} after, on {data['machine']['cpus']} CPUs.",
        "controller_step is wall time per call (the target); controller_step_thread_cpu is the "
        "same calls' thread CPU time (excludes time the scheduler gave other processes).",
        "",
        *timing_table(res),
        "",
        f"Ratio controller_step / naive (pinv + printed eq. 33, no guards): median "
        f"{ratio_med:.2f}, p99 {ratio_p99:.2f}.",
        f"Target p99 <= 150 us (wall time): {'met' if data['meets_target'] else 'NOT met'}.",
        "",
    ]
    write_results("bench_controller_step", data, "\n".join(lines))


if __name__ == "__main__":
    main()
