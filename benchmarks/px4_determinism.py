"""How far two PX4 SITL flights with the same seeds differ, on the simulated clock.

`python benchmarks/px4_determinism.py --runs 2 --barrier off on` flies the `ci_segment` on three
PX4 SITL (`tools/fly --set autopilot=px4_sitl`, the seeds and the 10 s start time of the graph's
defaults) `--runs` times per setting of the graph variable `px4_setpoint_barrier`, then compares
the runs of one setting pairwise: each coordinate's Table 3 mean, and sample by sample the bags'
ground-truth platform pose and joints at the same simulated instants (/fpr/ground_truth/state,
100 Hz): the largest |difference| over the whole run, over the trajectory (/fpr/reference's
first to last stamp), and the first instant the two differ at all. Needs $FPR_PX4_SITL (an
unpacked PX4 SITL build). `--compare DIR DIR...` compares existing run directories only.
Results: benchmarks/results/px4_determinism.{json,md} (with --name: px4_determinism_<name>).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from itertools import combinations
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
COORDS = ("x", "y", "z", "roll", "pitch", "yaw", "leg1_rev", "leg2_rev", "leg3_rev")


def fly(out: Path, barrier: str, trajectory: str, domain: int) -> dict:
    """One PX4 SITL flight into `out`; its wall time and outcome."""
    from fpr_sim.autopilots.px4_sitl import fly_set_args, free_instance_base

    root = Path(os.environ.get("FPR_PX4_SITL", ""))
    if not (root / "bin" / "px4").is_file():
        raise SystemExit("$FPR_PX4_SITL must name an unpacked PX4 SITL build (bin/px4, etc/)")
    base = free_instance_base(3)
    if base is None:
        raise SystemExit("no three free PX4 instance numbers in 0..9")
    cmd = [
        sys.executable,
        "-m",
        "fpr_bringup.fly",
        "--no-video",
        "--trajectory",
        trajectory,
        "--output",
        str(out),
        "--timeout",
        "900",
        *fly_set_args(base, root),
    ]
    if barrier != "default":
        cmd += ["--set", f"px4_setpoint_barrier={'true' if barrier == 'on' else 'false'}"]
    t0 = time.monotonic()
    # a graph of its own: another flight on the same domain mixes its topics into this one's
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID") or str(domain))
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env=env)
    wall = time.monotonic() - t0
    out.mkdir(parents=True, exist_ok=True)
    (out / "fly_stdout.txt").write_text(res.stdout + "\n--- stderr ---\n" + res.stderr)
    m = re.search(r"trajectory finished: ([0-9.]+) s of trajectory in ([0-9.]+) s wall", res.stdout)
    return {
        "dir": str(out),
        "barrier": barrier,
        "exit_code": res.returncode,
        "wall_s": round(wall, 1),
        "trajectory_wall_s": float(m.group(2)) if m else None,
        "command": " ".join(cmd[1:]),
        "ros_domain_id": env["ROS_DOMAIN_ID"],
    }


def load_run(run: Path) -> dict:
    """Ground truth by stamp [ns] -> (x, y, z, qx, qy, qz, qw, joints...), the trajectory's
    first and last reference stamps [ns], and Table 3's means."""
    from fpr_bringup.bag import BagReader

    r = BagReader(run / "bag")
    truth: dict[int, np.ndarray] = {}
    reversals, last = 0, -1
    for m in r.messages(["/fpr/ground_truth/state"]):
        s = r.decode(m)
        t = s.header.stamp.sec * 10**9 + s.header.stamp.nanosec
        p, q = s.platform.position, s.platform.orientation
        truth[t] = np.array([p.x, p.y, p.z, q.x, q.y, q.z, q.w, *s.joint_positions])
        reversals += t <= last  # another graph on the same ROS_DOMAIN_ID: not comparable
        last = t
    ref = [
        (lambda h: h.sec * 10**9 + h.nanosec)(r.decode(m).header.stamp)
        for m in r.messages(["/fpr/reference"])
    ]
    table = {}
    tp = run / "report" / "table3.json"
    if tp.exists():
        table = {
            row["coordinate"]: row["mean_abs_error"] for row in json.loads(tp.read_text())["table3"]
        }
    return {
        "truth_stamp_reversals": reversals,
        "truth": truth,
        "ref_ns": (min(ref), max(ref)) if ref else None,
        "table3": table,
    }


def _angle_deg(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle between unit quaternions, row by row [deg]."""
    dot = np.abs(np.sum(qa * qb, axis=1)).clip(0.0, 1.0)
    return np.degrees(2.0 * np.arccos(dot))


def compare(a: dict, b: dict, start_s: float = 10.0) -> dict:
    """Sample-by-sample difference of two runs on their common simulated instants."""
    common = sorted(set(a["truth"]) & set(b["truth"]))
    out: dict = {"common_samples": len(common)}
    if not common:
        return out
    xa = np.array([a["truth"][t] for t in common])
    xb = np.array([b["truth"][t] for t in common])
    t_s = np.array(common) * 1e-9
    pos = np.linalg.norm(xa[:, 0:3] - xb[:, 0:3], axis=1)
    ang = _angle_deg(xa[:, 3:7], xb[:, 3:7])
    joints = np.degrees(np.abs(xa[:, 7:] - xb[:, 7:])).max(axis=1)
    differ = np.flatnonzero(np.any(xa != xb, axis=1))
    out["first_difference_s"] = float(t_s[differ[0]]) if differ.size else None
    out["identical"] = not differ.size

    def worst(mask: np.ndarray) -> dict:
        if not mask.any():
            return {}
        first = int(np.flatnonzero(mask)[0])
        return {
            "samples": int(mask.sum()),
            "position_at_start_m": float(pos[first]),
            "position_rms_m": float(np.sqrt(np.mean(pos[mask] ** 2))),
            "position_m": float(pos[mask].max()),
            "orientation_deg": float(ang[mask].max()),
            "joint_deg": float(joints[mask].max()),
        }

    out["whole_run"] = worst(np.ones(len(common), bool))
    if a["ref_ns"] and b["ref_ns"]:
        # the reference holds the first sample from the bring-up to start_time_s, then the
        # trajectory runs to the last reference
        hi = min(a["ref_ns"][1], b["ref_ns"][1])
        lo = max(a["ref_ns"][0], b["ref_ns"][0])
        out["reference_from_s"] = (a["ref_ns"][0] * 1e-9, b["ref_ns"][0] * 1e-9)
        t = np.array(common)
        out["reference"] = worst((t >= lo) & (t <= hi))
        out["trajectory"] = worst((t >= round(start_s * 1e9)) & (t <= hi))
    out["table3_abs_difference"] = {
        c: abs(a["table3"][c] - b["table3"][c])
        for c in COORDS
        if c in a["table3"] and c in b["table3"]
    }
    return out


def markdown(doc: dict) -> str:
    lines = [
        "# PX4 SITL determinism: two flights with the same seeds",
        "",
        "`python benchmarks/px4_determinism.py " + doc["args"] + "`: the `ci_segment` on three "
        "PX4 SITL (`tools/fly --set autopilot=px4_sitl`, seed 1, trajectory at 10 s of simulated "
        "time), each pair of runs of one `px4_setpoint_barrier` setting compared at the same "
        "simulated instants (ground truth, 100 Hz): largest |difference| of the platform "
        "position [m] and orientation [deg] and of the joints [deg] over the trajectory (from "
        "10 s to the last /fpr/reference), of the position from the first reference (the "
        "bring-up's hover) and over the whole run; and each coordinate's Table 3 mean.",
        "",
        "| barrier | runs | first difference [s] | trajectory: position at 10 s [m] | rms [m] "
        "| max [m] | orientation [deg] | joints [deg] | from the bring-up: position [m] "
        "| whole run: position [m] | Table 3 means: largest difference |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in doc["pairs"]:
        c = p["comparison"]
        tr, wr, rr = c.get("trajectory", {}), c.get("whole_run", {}), c.get("reference", {})
        t3 = c.get("table3_abs_difference", {})
        big = max(t3, key=t3.get) if t3 else None
        lines.append(
            f"| {p['barrier']} | {p['runs'][0]} vs {p['runs'][1]} | "
            f"{c.get('first_difference_s')} | {tr.get('position_at_start_m', float('nan')):.3g} | "
            f"{tr.get('position_rms_m', float('nan')):.3g} | "
            f"{tr.get('position_m', float('nan')):.3g} | "
            f"{tr.get('orientation_deg', float('nan')):.3g} | "
            f"{tr.get('joint_deg', float('nan')):.3g} | "
            f"{rr.get('position_m', float('nan')):.3g} | "
            f"{wr.get('position_m', float('nan')):.3g} | "
            + (f"{big} {t3[big]:.3g}" if big else "-")
            + " |"
        )
    lines += [
        "",
        "Table 3 means per run (m, deg):",
        "",
        "| run | barrier | exit | wall [s] | trajectory wall [s] | " + " | ".join(COORDS) + " |",
        "|---|---|---|---|---|" + "---|" * len(COORDS),
    ]
    for i, r in enumerate(doc["runs"]):
        t3 = r.get("table3", {})
        lines.append(
            f"| {i} | {r['barrier']} | {r.get('exit_code')} | {r.get('wall_s')} | "
            f"{r.get('trajectory_wall_s')} | "
            + " | ".join(f"{t3[c]:.5g}" if c in t3 else "-" for c in COORDS)
            + " |"
        )
    if doc.get("note"):
        lines += ["", doc["note"]]
    m = doc["machine"]
    lines += [
        "",
        f"Ended {m['time_utc']} on {m['cpus']} CPUs; load average (1 min) at the end: "
        f"{m['load_avg_1min']:.2f} (a shared machine: what else ran is not controlled).",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=2, help="flights per barrier setting")
    ap.add_argument(
        "--barrier",
        nargs="+",
        default=["off", "on"],
        choices=["off", "on", "default"],
        help="default: the graph's own (today's main has no such variable)",
    )
    ap.add_argument("--trajectory", default="ci_segment")
    ap.add_argument(
        "--domain", type=int, default=7, help="ROS_DOMAIN_ID of the flights when it is unset"
    )
    ap.add_argument("--out", default="out/px4_determinism", help="run directories go here")
    ap.add_argument("--compare", nargs="+", default=[], help="existing run dirs: compare only")
    ap.add_argument("--name", default="", help="results file suffix")
    ap.add_argument("--note", default="", help="a paragraph for the results (load, what ran)")
    args = ap.parse_args()
    runs: list[dict] = []
    if args.compare:
        for d in args.compare:
            p = Path(d)
            meta = p / "determinism_run.json"
            runs.append(json.loads(meta.read_text()) if meta.exists() else {"dir": d})
            runs[-1].setdefault("barrier", "?")
    else:
        for barrier in args.barrier:
            for i in range(args.runs):
                out = Path(args.out) / f"{barrier}_{i}"
                print(f"flight {barrier} {i} -> {out}", flush=True)
                r = fly(out, barrier, args.trajectory, args.domain)
                (out / "determinism_run.json").write_text(json.dumps(r, indent=2))
                print(json.dumps(r), flush=True)
                runs.append(r)
    loaded = [load_run(Path(r["dir"])) for r in runs]
    for r, ld in zip(runs, loaded, strict=True):
        r["table3"] = ld["table3"]
        r["truth_stamp_reversals"] = ld["truth_stamp_reversals"]
        if ld["truth_stamp_reversals"]:
            print(f"warning: {r['dir']}: ground truth from another graph (ROS_DOMAIN_ID)")
    pairs = []
    for i, j in combinations(range(len(runs)), 2):
        if runs[i]["barrier"] != runs[j]["barrier"]:
            continue
        pairs.append(
            {
                "barrier": runs[i]["barrier"],
                "runs": [i, j],
                "comparison": compare(loaded[i], loaded[j]),
            }
        )
    doc = {
        "args": " ".join(sys.argv[1:]),
        "machine": machine(),
        "runs": runs,
        "pairs": pairs,
        "note": args.note,
    }
    name = "px4_determinism" + (f"_{args.name}" if args.name else "")
    write_results(name, doc, markdown(doc))


if __name__ == "__main__":
    main()
