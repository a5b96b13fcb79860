"""Headless real-time factor of fpr_sim: the 3-DSR at 1 kHz physics with its three emulated PX4
inner loops running, hovering on fpr_model's static hover commands (one command per drone per
control period, as the lockstep graph delivers them).

Side by side, in the same run: raw MuJoCo stepping of the same generated model (no inner loops,
no Python per step), the simulator with the inner loops at 250 Hz (PX4 v1.7 rate, the default)
and at 1 kHz, and the `paper` realism profile. Median and p99 over several runs.

    python benchmarks/bench_sim_rtf.py [--runs 7] [--sim-seconds 10]
Writes benchmarks/results/bench_sim_rtf.json and .md.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np

from fpr_model.description import load_description
from fpr_sim.core import Simulator, hover_commands, load_sim_config
from fpr_sim.realism import load_realism

RESULTS = Path(__file__).resolve().parent / "results"


def _sim_rtf(cfg, profile, sim_s: float) -> float:
    sim = Simulator(load_description("3dsr"), cfg, profile, seed=1)
    q0 = sim.fpr.nominal_configuration()
    cmds = hover_commands(sim.fpr, q0)
    sim.reset(q0, [a for _, a in cmds], on_stand=False)
    n = round(sim_s / cfg.control_period_s)
    t0 = time.perf_counter()
    for _ in range(n):
        for k, (thrust, att) in enumerate(cmds):
            sim.set_command(k, thrust, att)
        sim.step_control_period()
        sim.pop_mocap()
    wall = time.perf_counter() - t0
    return sim.time_s / wall


def _raw_rtf(cfg, sim_s: float) -> float:
    sim = Simulator(load_description("3dsr"), cfg, seed=1)
    m, d = sim.model, sim.data
    q0 = sim.fpr.nominal_configuration()
    cmds = hover_commands(sim.fpr, q0)
    sim.reset(q0, [a for _, a in cmds], on_stand=False)
    for k, (thrust, _) in enumerate(cmds):
        d.ctrl[sim.layout.motor_actuators[k]] = thrust / 4.0
    steps = round(sim_s * cfg.physics_rate_hz)
    t0 = time.perf_counter()
    mujoco.mj_step(m, d, steps)
    return sim_s / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--sim-seconds", type=float, default=10.0)
    args = ap.parse_args()
    base = load_sim_config()
    ideal = load_realism("ideal")
    paper = load_realism("paper")
    cases = {
        "raw MuJoCo mj_step (same model, no inner loops)": lambda: _raw_rtf(base, args.sim_seconds),
        "fpr_sim ideal, inner loops 250 Hz (default)": lambda: _sim_rtf(
            base, ideal, args.sim_seconds
        ),
        "fpr_sim ideal, inner loops 1 kHz": lambda: _sim_rtf(
            replace(base, inner_loop_rate_hz=1000.0), ideal, args.sim_seconds
        ),
        "fpr_sim paper profile, inner loops 250 Hz": lambda: _sim_rtf(
            base, paper, args.sim_seconds
        ),
    }
    results = {}
    for name, fn in cases.items():
        fn()  # warm-up
        vals = [fn() for _ in range(args.runs)]
        results[name] = {
            "median_rtf": float(np.median(vals)),
            "p99_low_rtf": float(np.percentile(vals, 1)),
            "min_rtf": float(np.min(vals)),
            "runs": vals,
        }
        print(f"{name}: median {results[name]['median_rtf']:.1f}x real time")
    raw = results["raw MuJoCo mj_step (same model, no inner loops)"]["median_rtf"]
    for r in results.values():
        r["ratio_to_raw"] = r["median_rtf"] / raw
    meta = {
        "robot": "3dsr",
        "physics_rate_hz": base.physics_rate_hz,
        "control_period_s": base.control_period_s,
        "sim_seconds_per_run": args.sim_seconds,
        "runs": args.runs,
        "target_rtf": 50.0,
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "machine": platform.machine(),
        "note": "shared 2-core machine; other jobs may run concurrently",
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "bench_sim_rtf.json").write_text(
        json.dumps({"meta": meta, "results": results}, indent=2)
    )
    lines = [
        "# fpr_sim headless real-time factor (3-DSR, 1 kHz physics)",
        "",
        f"{args.runs} runs of {args.sim_seconds} s simulated each, hover commands every "
        f"{base.control_period_s * 1000:.0f} ms; target >= 50x. RTF = simulated / wall time; "
        "p99-low is the 1st percentile (the slow tail).",
        "",
        "| case | median RTF | p99-low RTF | ratio to raw MuJoCo |",
        "|---|---|---|---|",
    ]
    for name, r in results.items():
        lines.append(
            f"| {name} | {r['median_rtf']:.1f}x | {r['p99_low_rtf']:.1f}x | "
            f"{r['ratio_to_raw']:.2f} |"
        )
    lines += ["", f"MuJoCo {meta['mujoco']}, Python {meta['python']}, {meta['note']}."]
    (RESULTS / "bench_sim_rtf.md").write_text("\n".join(lines) + "\n")
    print((RESULTS / "bench_sim_rtf.md").read_text())


if __name__ == "__main__":
    main()
