"""The estimator's filter step, this tree's filter beside an earlier commit's, in one run (issue
32): one paper-profile flight (bench_estimator's SimPlant, seed 0, the graph's filter settings)
records the calls fpr_estimator's filter gets, and they are replayed into a fresh filter of
each version in lockstep (every call to each version in turn), timing predict_to + update per
measurement (wall and the thread's CPU time, which leaves out the waits for a CPU).

Modes: `warm` (the calls back to back, `--repeats` times), `cold` (once, a 32 MB array read
before each step: the caches of a node that shares the CPUs with the graph), and, with `--fifo
PRIO`, `warm` again under SCHED_FIFO (needs CAP_SYS_NICE; what the graph's `rt_priority` gives
its nodes): the wall time without the scheduler's preemptions by other processes. Python's
garbage collections are counted (gc.callbacks): one inside a step would be the step's cost too.
`--mocap-covariance`: every update carries its covariance R (the filter's default, as an array),
as fpr_mocap's configurations do in the flight graph (R's checks are then part of the step).

    python benchmarks/bench_estimator_step.py [--before REF] [--duration 20] [--repeats 2]
        [--fifo 10] [--mocap-covariance]
writes benchmarks/results/bench_estimator_step.{json,md}.
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def load_before(ref: str, tmp: Path, suffix: str = ""):
    """kalman.py and fpr_model/forward_terms.py as of git `ref`, loaded as modules (the kalman
    importing that forward_terms, and that ref's configuration maps from fpr_model/model.py);
    `suffix` names the modules apart when several refs are loaded."""

    def show(path: str) -> str:
        return subprocess.run(
            ["git", "-C", str(REPO), "show", f"{ref}:{path}"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout

    ft, mo, ka = (f"{name}_before{suffix}" for name in ("forward_terms", "model", "kalman"))
    (tmp / f"{ft}.py").write_text(show("fpr_model/fpr_model/forward_terms.py"))
    src = show("fpr_estimator/fpr_estimator/kalman.py").replace(
        "from fpr_model.forward_terms import", f"from {ft} import"
    )
    (tmp / f"{mo}.py").write_text(show("fpr_model/fpr_model/model.py"))
    # its globals are looked up at call time: these names, rebound last, are the ref's
    src += f"\nfrom {mo} import difference_configuration, integrate_configuration\n"
    (tmp / f"{ka}.py").write_text(src)
    if str(tmp) not in sys.path:
        sys.path.insert(0, str(tmp))
    spec = importlib.util.spec_from_file_location(ka, tmp / f"{ka}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def record_calls(duration_s: float):
    """The calls of one paper-profile flight to the graph's filter (bench_estimator's CallLog)."""
    import bench_estimator as be
    import bench_tracking

    from fpr_estimator import model_plant as mp
    from fpr_estimator.kalman import FprKalmanFilter
    from fpr_model.description import load_description
    from fpr_model.model import FprModel
    from fpr_model.trajectory import load_trajectory

    desc = load_description("3dsr")
    model = FprModel(desc)
    traj = load_trajectory("table2", joint_names=desc.joint_names)
    cfg = bench_tracking.graph_filter_config()
    kf = FprKalmanFilter(model, cfg)
    log = be.CallLog(kf)
    mp.fly(be.SimPlant(desc, model, traj, "paper", 0), {"graph": kf}, mp.PAPER_LIKE, duration_s)
    return model, cfg, log.calls, kf


def replay(versions: dict, model, cfg, calls, cold: bool, flush: np.ndarray) -> tuple:
    """The calls into a fresh filter of each version, in lockstep (each call to every version
    before the next call: no drift of the machine's load between the versions). Wall and CPU
    time [us] of each predict_to + update pair per version, and the filters at the end."""
    import dataclasses

    kfs = {}
    for name, mod in versions.items():
        names = {f.name for f in dataclasses.fields(mod.FilterConfig)}
        kw = {k: v for k, v in dataclasses.asdict(cfg).items() if k in names}
        kfs[name] = mod.FprKalmanFilter(model, mod.FilterConfig(**kw))
    wall = {k: [] for k in kfs}
    cpu = {k: [] for k in kfs}
    i = 0
    while i < len(calls):
        c = calls[i]
        if c[0] == "predict_to" and i + 1 < len(calls) and calls[i + 1][0] == "update":
            u = calls[i + 1][1:]
            for name, kf in kfs.items():
                if cold:
                    flush.sum()
                c0, t0 = time.thread_time(), time.perf_counter()
                kf.predict_to(c[1])
                kf.update(*u)
                wall[name].append(time.perf_counter() - t0)
                cpu[name].append(time.thread_time() - c0)
            i += 2
            continue
        for kf in kfs.values():
            getattr(kf, c[0])(*c[1:])
        i += 1
    return (
        {k: np.array(v) * 1e6 for k, v in wall.items()},
        {k: np.array(v) * 1e6 for k, v in cpu.items()},
        kfs,
    )


def stats(w: np.ndarray, c: np.ndarray) -> dict:
    return {
        "steps": int(w.size),
        "median_us": float(np.median(w)),
        "p99_us": float(np.percentile(w, 99)),
        "cpu_median_us": float(np.median(c)),
        "cpu_p99_us": float(np.percentile(c, 99)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--before",
        default="",
        help="git ref of the filter to compare with (REF1,REF2,...: several, named by ref)",
    )
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--fifo", type=int, default=0, help="also under SCHED_FIFO at this priority")
    ap.add_argument(
        "--mocap-covariance",
        action="store_true",
        help="every update carries a covariance, as fpr_mocap's configurations do",
    )
    args = ap.parse_args()
    import fpr_estimator.kalman as after

    load0 = list(os.getloadavg())
    t_start = time.time()
    model, cfg, calls, flown = record_calls(args.duration)
    if args.mocap_covariance:
        R = flown._R_default
        calls = [c if c[0] != "update" else (*c[:3], R.copy()) for c in calls]
    tmp = Path(tempfile.mkdtemp(prefix="bench_estimator_step_"))
    versions = {"after": after}
    refs = [r for r in args.before.split(",") if r]
    if len(refs) == 1:
        versions = {"before": load_before(refs[0], tmp), "after": after}
    elif refs:
        versions = {r: load_before(r, tmp, f"_{i}") for i, r in enumerate(refs)}
        versions["after"] = after
    flush = np.ones(4_000_000)  # 32 MB, more than this machine's last-level cache
    gc_counts = {0: 0, 1: 0, 2: 0}

    def on_gc(phase, info):
        if phase == "start":
            gc_counts[info["generation"]] += 1

    gc.callbacks.append(on_gc)
    modes = [("warm", False, False), ("cold", True, False)]
    fifo_note = ""
    if args.fifo:
        # warm only: the cold mode's 32 MB reads would hold a core under SCHED_FIFO for long
        modes.append(("warm_fifo", False, True))
    results: dict = {}
    for mode, cold, fifo in modes:
        if fifo:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo))
            except OSError as exc:
                fifo_note = f"SCHED_FIFO refused: {exc}"
                break
        acc = {k: ([], []) for k in versions}
        for _ in range(1 if cold else args.repeats):  # a cold step costs ~3 ms of reads
            w, c, ends = replay(versions, model, cfg, calls, cold, flush)
            for name in versions:
                acc[name][0].append(w[name])
                acc[name][1].append(c[name])
        if fifo:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        results[mode] = {
            k: stats(np.concatenate(w), np.concatenate(c)) for k, (w, c) in acc.items()
        }
    gc.callbacks.remove(on_gc)
    dv = {k: float(np.abs(kf.v - flown.v).max()) for k, kf in ends.items()}
    data = {
        "benchmark": "bench_estimator_step",
        "command": "python benchmarks/bench_estimator_step.py " + " ".join(sys.argv[1:]),
        "before": args.before or None,
        "mocap_covariance": args.mocap_covariance,
        "flight": f"Table 2, {args.duration:g} s, fpr_sim paper profile, seed 0, graph settings",
        "results": results,
        "gc_collections_during_replays": gc_counts,
        "final_velocity_max_abs_difference_from_the_flown_filter": dv,
        "fifo_note": fifo_note,
        "load_average_1_5_15_at_start": load0,
        "load_average_1_5_15_at_end": list(os.getloadavg()),
        "wall_s": time.time() - t_start,
        "machine": machine(),
    }
    la0, la1 = data["load_average_1_5_15_at_start"], data["load_average_1_5_15_at_end"]
    lines = [
        "# bench_estimator_step",
        "",
        f"`{data['command']}`",
        "",
        f"{data['machine']['time_utc']}, {data['machine']['cpus']} CPUs, load average (1/5/15 "
        f"min) {la0[0]:.1f}/{la0[1]:.1f}/{la0[2]:.1f} at the start, "
        f"{la1[0]:.1f}/{la1[1]:.1f}/{la1[2]:.1f} at the end; wall {data['wall_s']:.0f} s. "
        f"{data['flight']}; the flight's calls replayed into both versions in lockstep, "
        f"{args.repeats} times warm, once cold"
        f"{', each update with its covariance R' if args.mocap_covariance else ''}. `before`: "
        f"{args.before or '(none)'}, `after`: this tree. {fifo_note}",
        "",
        "| mode | version | steps | median [us] | p99 [us] | CPU median [us] | CPU p99 [us] |",
        "|---|---|---|---|---|---|---|",
    ]
    for mode, per in results.items():
        for name, s in per.items():
            lines.append(
                f"| {mode} | {name} | {s['steps']} | {s['median_us']:.0f} | {s['p99_us']:.0f} | "
                f"{s['cpu_median_us']:.0f} | {s['cpu_p99_us']:.0f} |"
            )
    lines += [
        "",
        f"Garbage collections during the replays (generation: count): {gc_counts}. Final "
        f"velocity against the flown filter's, max |difference|: {dv}.",
        "",
    ]
    write_results("bench_estimator_step", data, "\n".join(lines))


if __name__ == "__main__":
    main()
