"""The drones' inner loops in flights already flown: how each drone's attitude follows the
attitude set-point the controller sent it, and, for a PX4 SITL flight, what PX4 flew on (its
ULog, <run>/px4/wd_<k>/log/*/*.ulg, read with pyulog).

    python benchmarks/px4_inner_loop.py RUN_DIR [RUN_DIR ...] [--name px4_inner_loop]

Per drone, over the trajectory's window (sim time 10..90 s of Table 2):
- tracking: the set-point (DroneCommand attitude, held) against the drone's attitude in the
  MOCAP frames: mean and p95 of the tilt of the error rotation [deg]; the lag [ms] that best
  aligns the set-point's thrust axis with the drone's (cross-correlation, 5 ms steps); the
  spread (1 sigma) of the set-point's tilt [deg] and of its thrust [N];
- PX4 only: PX4's attitude estimate (vehicle_attitude) against the MOCAP attitude [deg]; the
  shift [ms] of the MOCAP positions that best matches the external-vision observations EKF2
  fused at their sample times (estimator_aid_src_ev_pos; 0: the vision is fused at its
  exposure time); the age [ms] of each attitude set-point when PX4 took it (its
  vehicle_attitude_setpoint stamp minus the frame stamp of the DroneCommand it carries).
Writes benchmarks/results/NAME.json and .md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402
from fpr_bringup.bag import BagReader, stamp_ns  # noqa: E402

#: ENU world -> NED world, and FLU body -> FRD body (R_ned_frd = T R_enu_flu F)
T_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
F_FLU_FRD = np.diag([1.0, -1.0, -1.0])
WINDOW_S = (10.0, 90.0)


def read_bag(run: Path, n: int):
    """(commands {k: (t, q_xyzw, thrust_n)}, mocap t, {k: (q_xyzw, p_m)} valid samples only)."""
    r = BagReader(run / "bag")
    cmds = {}
    for k in range(1, n + 1):
        rows = [
            (stamp_ns(d.header.stamp) / 1e9, d.attitude, d.thrust_n)
            for d in (r.decode(m) for m in r.messages([f"/fpr/drone{k}/command"]))
        ]
        cmds[k] = (
            np.array([t for t, _, _ in rows]),
            np.array([(a.x, a.y, a.z, a.w) for _, a, _ in rows]),
            np.array([f for _, _, f in rows]),
        )
    t, q, p = [], {k: [] for k in cmds}, {k: [] for k in cmds}
    for m in r.messages(["/mocap/frame"]):
        d = r.decode(m)
        t.append(stamp_ns(d.header.stamp) / 1e9)
        names = list(d.body_names)
        for k in cmds:
            pose = d.poses[names.index(f"drone{k}")]
            o, x = pose.orientation, pose.position
            q[k].append((o.x, o.y, o.z, o.w))
            p[k].append((x.x, x.y, x.z))
    t = np.array(t)
    mocap = {}
    for k in cmds:
        qk, pk = np.array(q[k]), np.array(p[k])
        ok = np.all(np.isfinite(qk), axis=1) & (np.linalg.norm(np.nan_to_num(qk), axis=1) > 0.5)
        mocap[k] = (t[ok], qk[ok], pk[ok])
    return cmds, mocap


def tracking(cmd, mocap) -> dict[str, float]:
    tc, qc, fc = cmd
    tm, qm, _ = mocap
    sel = (tm >= WINDOW_S[0]) & (tm <= WINDOW_S[1])
    idx = np.clip(np.searchsorted(tc, tm[sel], side="right") - 1, 0, len(tc) - 1)
    rc, ra = Rotation.from_quat(qc[idx]), Rotation.from_quat(qm[sel])
    err = (rc.inv() * ra).as_rotvec()
    tilt = np.degrees(np.linalg.norm(err[:, :2], axis=1))
    zc, za = rc.apply([0.0, 0.0, 1.0]), ra.apply([0.0, 0.0, 1.0])
    dt = float(np.median(np.diff(tm[sel])))
    lags = []
    for ax in (0, 1):
        a, b = zc[:, ax] - zc[:, ax].mean(), za[:, ax] - za[:, ax].mean()
        cc = [float(np.dot(a[: len(a) - k], b[k:])) for k in range(60)]
        lags.append(int(np.argmax(cc)) * dt * 1e3)
    fsel = (tc >= WINDOW_S[0]) & (tc <= WINDOW_S[1])
    return {
        "tilt_error_mean_deg": float(tilt.mean()),
        "tilt_error_p95_deg": float(np.percentile(tilt, 95)),
        "lag_ms": float(np.mean(lags)),
        "setpoint_tilt_std_deg": float(np.degrees(np.std(zc[:, :2], axis=0)).mean()),
        "setpoint_thrust_std_n": float(np.std(fc[fsel])),
    }


def px4_side(ulog: Path, cmd, mocap) -> dict[str, float]:
    from pyulog import ULog

    topics = ["vehicle_attitude", "vehicle_attitude_setpoint", "estimator_aid_src_ev_pos"]
    u = ULog(str(ulog), topics)
    data = {d.name: d.data for d in u.data_list if d.multi_id == 0}
    tm, qm, pm = mocap
    out: dict[str, float] = {}
    # PX4's attitude estimate against the MOCAP attitude at its sample time
    va = data["vehicle_attitude"]
    tp = va["timestamp_sample"] / 1e6
    qp = np.stack([va[f"q[{i}]"] for i in (1, 2, 3, 0)], axis=1)
    sel = (tp >= WINDOW_S[0]) & (tp <= WINDOW_S[1])
    ia = np.clip(np.searchsorted(tm, tp[sel]), 0, len(tm) - 1)
    truth = Rotation.from_matrix(T_ENU_NED @ Rotation.from_quat(qm[ia]).as_matrix() @ F_FLU_FRD)
    e = (truth.inv() * Rotation.from_quat(qp[sel])).as_rotvec()
    out["estimate_tilt_error_mean_deg"] = float(np.degrees(np.linalg.norm(e[:, :2], axis=1)).mean())
    out["estimate_yaw_error_mean_deg"] = float(np.degrees(np.abs(e[:, 2])).mean())
    # vision: the MOCAP shift that best explains the fused observations (NED x = ENU y)
    ev = data["estimator_aid_src_ev_pos"]
    ts = ev["timestamp_sample"] / 1e6
    sel = (ts >= WINDOW_S[0] + 2.0) & (ts <= WINDOW_S[1] - 2.0)
    shifts = np.arange(-20, 21) * 1e-3
    res = [
        float(np.mean(np.abs(ev["observation[0]"][sel] - np.interp(ts[sel] + s, tm, pm[:, 1]))))
        for s in shifts
    ]
    out["vision_best_shift_ms"] = float(shifts[int(np.argmin(res))] * 1e3)
    out["vision_residual_mm"] = float(min(res) * 1e3)
    # set-point age: PX4's stamp of an attitude set-point minus its frame's stamp
    tc, qc, _ = cmd
    rc = Rotation.from_matrix(T_ENU_NED @ Rotation.from_quat(qc).as_matrix() @ F_FLU_FRD)
    vs = data["vehicle_attitude_setpoint"]
    tsp = vs["timestamp"] / 1e6
    qsp = np.stack([vs[f"q_d[{i}]"] for i in (1, 2, 3, 0)], axis=1)
    ages = []
    for i in np.flatnonzero((tsp >= WINDOW_S[0]) & (tsp <= WINDOW_S[1])):
        j = np.flatnonzero((tc > tsp[i] - 0.1) & (tc <= tsp[i] + 0.01))
        if j.size:
            ang = np.linalg.norm((rc[j].inv() * Rotation.from_quat(qsp[i])).as_rotvec(), axis=1)
            if ang.min() < 1e-3:
                ages.append(tsp[i] - tc[j[np.argmin(ang)]])
    if ages:
        a = np.array(ages) * 1e3
        out["setpoint_age_median_ms"] = float(np.median(a))
        out["setpoint_age_min_ms"] = float(a.min())
        out["setpoint_age_max_ms"] = float(a.max())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("runs", nargs="+", help="flight output directories (bag/, px4/)")
    ap.add_argument("--label", action="append", help="a label per run (default: its path)")
    ap.add_argument("--drones", type=int, default=3)
    ap.add_argument("--name", default="px4_inner_loop")
    ap.add_argument(
        "--note", action="append", default=[], help="a line for the results' notes (repeatable)"
    )
    args = ap.parse_args()
    labels = args.label or args.runs
    if len(labels) != len(args.runs):
        raise SystemExit("--label: one per run")
    results = []
    for run, lab in zip(args.runs, labels, strict=True):
        run = Path(run)
        cmds, mocap = read_bag(run, args.drones)
        for k in cmds:
            row = {"run": lab, "drone": k, **tracking(cmds[k], mocap[k])}
            logs = sorted(run.glob(f"px4/wd_{k}/log/*/*.ulg"))
            if logs:
                row.update(px4_side(logs[-1], cmds[k], mocap[k]))
            results.append(row)
            print(row, flush=True)
    cols = [
        ("tilt_error_mean_deg", "set-point to attitude: tilt error mean [deg]", ".2f"),
        ("tilt_error_p95_deg", "p95 [deg]", ".2f"),
        ("lag_ms", "lag [ms]", ".0f"),
        ("setpoint_tilt_std_deg", "set-point tilt 1 sigma [deg]", ".2f"),
        ("setpoint_thrust_std_n", "thrust 1 sigma [N]", ".2f"),
        ("estimate_tilt_error_mean_deg", "PX4 estimate vs MOCAP: tilt [deg]", ".2f"),
        ("estimate_yaw_error_mean_deg", "yaw [deg]", ".2f"),
        ("vision_best_shift_ms", "vision fused at exposure + [ms]", ".0f"),
        ("vision_residual_mm", "its residual [mm]", ".2f"),
        ("setpoint_age_median_ms", "set-point age at PX4: median [ms]", ".0f"),
        ("setpoint_age_min_ms", "min [ms]", ".0f"),
        ("setpoint_age_max_ms", "max [ms]", ".0f"),
    ]
    md = [
        "# The drones' inner loops in flown flights",
        "",
        "`python benchmarks/px4_inner_loop.py RUN_DIR ...` (module docstring: definitions).",
        "",
        "| run | drone | " + " | ".join(c[1] for c in cols) + " |",
        "|---|---|" + "---|" * len(cols),
    ]
    for r in results:
        cells = ["—" if c not in r else format(r[c], f) for c, _, f in cols]
        md.append(f"| {r['run']} | {r['drone']} | " + " | ".join(cells) + " |")
    if args.note:
        md += ["", "Notes:", "", *(f"- {n}" for n in args.note)]
    m = machine()
    md += [
        "",
        f"Ended {m['time_utc']} on {m['cpus']} CPUs; load average at the end: "
        f"{m['load_avg_1min']:.2f} (a shared machine: what else ran is not controlled).",
    ]
    data = {"benchmark": "px4_inner_loop", "rows": results, "notes": args.note, "machine": m}
    write_results(args.name, data, "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
