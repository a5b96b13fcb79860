"""What any filter can reach (issue 32): the velocity error of the best linear estimator of the
paper profile's gusts, and of a fixed filter design on bench_estimator's two plants, beside the
constant-velocity (CV) filter's tuned error from bench_estimator's results.

The robot linearised at a configuration q (paper coordinates, n_q): q' = v, v' = a_model + a_d,
with the unmodelled acceleration a_d = G f_d, G = M^-1 J^T (eq. 23) and f_d the drones' gust
forces, each an Ornstein-Uhlenbeck process per world axis (fpr_sim's `paper` profile: std
`std_n`, correlation time `correlation_time_s`, config/params/realism.yaml); MOCAP measures q
every dt with bench_estimator's noise (1 mm, 0.5 deg, 0.7 deg on a joint) or the MOCAP fit's
(fpr_mocap `fit_platform_and_drones`, docs/estimator.md). The model's own acceleration is known
to every model-based filter, so it drops out of the error.

- `floor`: the stationary Kalman filter of that model (gust statistics known exactly, Van Loan
  discretisation): no estimator of the velocity from these measurements has a lower error
  covariance on this linear Gaussian model (the true plant adds mass errors, the autopilots' lag
  and the linearisation on top: the floor is a lower bound).
- `design`: a filter with the estimator's structure (b a random walk of force-shaped density
  d_f, white acceleration densities; FprKalmanFilter's F and Q) and its stationary gain, run on
  (a) a plant with no disturbance at all (MOCAP noise only: the model plant's bound, whose
  only unmodelled force is a constant mass error) and (b) the gusts: the error covariance of
  the mismatched filter (Lyapunov equation of the truth and the error together).
- `--measure`: one paper-profile flight (bench_estimator's SimPlant, seed 0, bench_estimator's
  MOCAP) replayed into the graph's filter fed (1) the commanded forces through the input lag,
  (2) the drones' actual thrust vectors (lag 0), (3) those plus the gust forces fpr_sim applied
  (lag 0): what a perfect input model and a perfect gust sensor would give.

    python benchmarks/bench_estimator_floor.py [--measure] [--duration 80]
writes benchmarks/results/bench_estimator_floor.{json,md}.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.linalg import expm, solve_discrete_are, solve_discrete_lyapunov

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, machine, write_results  # noqa: E402

DT_S = 0.005
#: MOCAP noise (1 sigma) on the platform position [m], orientation [rad] and each joint [rad]:
#: bench_estimator's (model_plant.PAPER_LIKE) and the MOCAP fit's (bench_mocap_solver)
MOCAP = {
    "bench": (1e-3, math.radians(0.5), math.radians(0.5) * math.sqrt(2.0)),
    "fit": (0.74e-3, math.radians(0.077), math.radians(0.09)),
}
#: force-shaped densities of the design sweep [N/s/sqrt(Hz)], each with the graph's white
#: accelerations and with LOW_ACCEL on every group (near bench_estimator's model-plant tuning)
DF_SWEEP = [0.003, 0.01, 0.03, 0.1, 0.3, 0.5, 1.0]
LOW_ACCEL = 0.004
GROUPS = ("linear", "angular", "joint")


def van_loan(A: np.ndarray, Qc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of x' = A x + w, E[w w^T] = Qc delta: (F, Q) over dt."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = Qc
    M[n:, n:] = A.T
    E = expm(M * dt)
    F = E[n:, n:].T
    return F, F.dot(E[:n, n:])


def groups(P_vv: np.ndarray) -> dict[str, float]:
    """Velocity error per group from its covariance (n_q x n_q): linear [mm/s] and angular
    [deg/s] as norms, joints [deg/s] per coordinate, as bench_estimator's RMSE."""
    d = np.diag(P_vv)
    return {
        "linear": 1e3 * math.sqrt(d[0:3].sum()),
        "angular": math.degrees(math.sqrt(d[3:6].sum())),
        "joint": math.degrees(math.sqrt(d[6:].mean())),
    }


class Linearised:
    """The robot's error model at q: state [q, v, a_d] (3 n_q), measurement H = [I 0 0]."""

    def __init__(self, G: np.ndarray, sigma: tuple[float, float, float], dt: float = DT_S):
        self.G, self.n, self.dt = G, G.shape[0], dt
        n = self.n
        self.H = np.zeros((n, 3 * n))
        self.H[:, :n] = np.eye(n)
        sp, sr, sj = sigma
        self.R = np.diag([sp**2] * 3 + [sr**2] * 3 + [sj**2] * (n - 6))

    def gust_truth(self, std_n: float, tau_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(F, Q) of the gusts: a_d = G f_d, f_d Ornstein-Uhlenbeck (std, tau) per axis."""
        n = self.n
        A = np.zeros((3 * n, 3 * n))
        A[:n, n : 2 * n] = np.eye(n)
        A[n : 2 * n, 2 * n :] = np.eye(n)
        A[2 * n :, 2 * n :] = -np.eye(n) / tau_s
        Qc = np.zeros_like(A)
        Qc[2 * n :, 2 * n :] = (2.0 * std_n**2 / tau_s) * self.G.dot(self.G.T)
        return van_loan(A, Qc, self.dt)

    def design(self, d_f: float, accel: tuple[float, float, float]) -> tuple:
        """FprKalmanFilter's kinematic F and its Q for the force-shaped b (density d_f) and the
        white accelerations (linear, angular, joint): Q_bb = d_f^2 dt G G^T, no cross terms."""
        n, dt = self.n, self.dt
        F = np.eye(3 * n)
        F[:n, n : 2 * n] = dt * np.eye(n)
        F[:n, 2 * n :] = 0.5 * dt * dt * np.eye(n)
        F[n : 2 * n, 2 * n :] = dt * np.eye(n)
        qa = np.array([accel[0] ** 2] * 3 + [accel[1] ** 2] * 3 + [accel[2] ** 2] * (n - 6))
        Q = np.zeros((3 * n, 3 * n))
        i = np.arange(n)
        Q[i, i] = qa * dt**3 / 3.0
        Q[i, i + n] = Q[i + n, i] = qa * dt**2 / 2.0
        Q[i + n, i + n] = qa * dt
        Q[2 * n :, 2 * n :] = d_f**2 * dt * self.G.dot(self.G.T)
        return F, Q

    def gain(self, F: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """The stationary Kalman gain of (F, Q, H, R)."""
        reg = 1e-16 * np.eye(F.shape[0])  # Q is singular in the position rows
        P = solve_discrete_are(F.T, self.H.T, Q + reg, self.R)
        return P.dot(self.H.T).dot(np.linalg.inv(self.H.dot(P).dot(self.H.T) + self.R))

    def floor(self, std_n: float, tau_s: float) -> dict[str, float]:
        """The optimal filter's posterior velocity error on the gusts."""
        F, Q = self.gust_truth(std_n, tau_s)
        K = self.gain(F, Q)
        P = solve_discrete_lyapunov((np.eye(F.shape[0]) - K.dot(self.H)).dot(F), self._noise(K, Q))
        n = self.n
        return groups(P[n : 2 * n, n : 2 * n])

    def _noise(self, K: np.ndarray, Q: np.ndarray) -> np.ndarray:
        IKH = np.eye(K.shape[0]) - K.dot(self.H)
        return IKH.dot(Q).dot(IKH.T) + K.dot(self.R).dot(K.T)

    def mismatched(self, Ff, Qf, truth: tuple | None) -> dict[str, float]:
        """Posterior velocity error of the filter (Ff, Qf) on `truth` = (F_t, Q_t) of the gusts,
        or None (no disturbance: MOCAP noise alone). The error e = x - x_hat obeys
        e' = (I - KH)(Ff e + (F_t - Ff) x + w) - K v, where only the disturbance part x_d of the
        truth enters (F_t - Ff is zero elsewhere): Lyapunov equation of z = [x_d, e]."""
        n = self.n
        K = self.gain(Ff, Qf)
        IKH = np.eye(3 * n) - K.dot(self.H)
        if truth is None:
            P = solve_discrete_lyapunov(IKH.dot(Ff), K.dot(self.R).dot(K.T))
            return groups(P[n : 2 * n, n : 2 * n])
        Ft, Qt = truth
        D = (Ft - Ff)[:, 2 * n :]
        A = np.zeros((4 * n, 4 * n))
        A[:n, :n] = Ft[2 * n :, 2 * n :]
        A[n:, :n] = IKH.dot(D)
        A[n:, n:] = IKH.dot(Ff)
        Qz = np.zeros_like(A)
        Qz[:n, :n] = Qt[2 * n :, 2 * n :]
        Qz[:n, n:] = Qt[2 * n :, :].dot(IKH.T)
        Qz[n:, :n] = Qz[:n, n:].T
        Qz[n:, n:] = self._noise(K, Qt)
        P = solve_discrete_lyapunov(A, Qz)
        e = P[n:, n:]
        return groups(e[n : 2 * n, n : 2 * n])


def design_key(d_f: float, accel: tuple[float, float, float]) -> str:
    return f"d_f {d_f:g}, white " + "/".join(f"{a:g}" for a in accel)


def bench_rows(tag: str) -> dict | None:
    """bench_estimator's measured rows (results JSON) of one plant, None when absent."""
    f = RESULTS / f"bench_estimator{tag}.json"
    if not f.is_file():
        return None
    data = json.loads(f.read_text())

    def row(name):
        r = data["results"][name]
        return {
            "linear": r["linear_velocity_m_s"] * 1e3,
            "angular": math.degrees(r["angular_velocity_rad_s"]),
            "joint": math.degrees(r["joint_velocity_rad_s"]),
        }

    return {"time_utc": data["time_utc"], "cv_tuned": row("cv_tuned"), "model": row("model")}


def measure(duration_s: float) -> dict:
    """The graph's filter on one paper-profile flight (bench_estimator's SimPlant, seed 0) fed
    the commanded forces, the actual thrust vectors, and those plus the gust forces."""
    import bench_estimator as be
    import bench_tracking

    from fpr_estimator import model_plant as mp
    from fpr_estimator.kalman import FprKalmanFilter
    from fpr_model import quaternion as quat
    from fpr_model.description import load_description
    from fpr_model.model import FprModel
    from fpr_model.trajectory import load_trajectory

    desc = load_description("3dsr")
    model = FprModel(desc)
    traj = load_trajectory("table2", joint_names=desc.joint_names)
    plant = be.SimPlant(desc, model, traj, "paper", 0)
    g = bench_tracking.graph_filter_config()
    lag0 = dataclasses.replace(g, input_lag_s=0.0)
    kfs = {
        "commanded_forces_input_lag": FprKalmanFilter(model, g),
        "actual_thrust_vectors": FprKalmanFilter(model, lag0),
        "actual_thrust_vectors_and_gusts": FprKalmanFilter(model, lag0),
    }
    err = {k: [] for k in kfs}
    drones = plant.sim.layout.drone_bodies
    next_meas, pending = 0.0, []
    for _ in range(round(duration_s / DT_S)):  # model_plant.fly's loop
        t = plant.t
        while next_meas <= t + 1e-9:
            m = plant.measure(mp.PAPER_LIKE, t if abs(next_meas - t) <= 1e-9 else next_meas)
            if m is not None:
                pending.append(m)
            next_meas += 1.0 / mp.PAPER_LIKE.rate_hz
        arrived = [m for m in pending if m.arrival_s <= t + 1e-9]
        pending = [m for m in pending if m.arrival_s > t + 1e-9]
        f_cmd = plant.control()
        f_act = np.concatenate(
            [s.thrust_n * np.array(quat.z_axis(s.quat_xyzw)) for s in plant.sim.drone_states()]
        )
        f_gust = plant.sim.data.xfrc_applied[drones, 0:3].reshape(-1)
        inputs = {
            "commanded_forces_input_lag": f_cmd,
            "actual_thrust_vectors": f_act,
            "actual_thrust_vectors_and_gusts": f_act + f_gust,
        }
        for name, kf in kfs.items():
            for m in arrived:
                kf.predict_to(t)
                kf.update(m.stamp_s, m.q)
            kf.predict_to(t)
            if kf.initialized and t >= 1.0:
                err[name].append(kf.estimate().v - plant.v)
            kf.set_input(t, inputs[name])
        plant.advance(DT_S)
    out = {}
    for name, e in err.items():
        e = np.array(e)
        out[name] = {
            "linear": 1e3 * math.sqrt(np.mean(np.sum(e[:, 0:3] ** 2, 1))),
            "angular": math.degrees(math.sqrt(np.mean(np.sum(e[:, 3:6] ** 2, 1)))),
            "joint": math.degrees(math.sqrt(np.mean(e[:, 6:] ** 2))),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--measure", action="store_true", help="also the paper-profile replays")
    ap.add_argument("--duration", type=float, default=80.0)
    args = ap.parse_args()
    import yaml

    from fpr_estimator.kalman import FilterConfig
    from fpr_model.description import load_description
    from fpr_model.forward_terms import force_acceleration_map
    from fpr_model.model import FprModel

    t_start = time.time()
    repo = Path(__file__).resolve().parents[1]
    gusts = yaml.safe_load((repo / "config/params/realism.yaml").read_text())["profiles"]
    gusts = gusts["paper"]["gusts"]
    std_n, tau_s = float(gusts["std_n"]), float(gusts["correlation_time_s"])
    model = FprModel(load_description("3dsr"))
    q = model.nominal_configuration()
    G = force_acceleration_map(model, q, np.zeros(model.n_q))
    cfg = FilterConfig()
    accel = (cfg.accel_density_linear, cfg.accel_density_angular, cfg.accel_density_joint)
    res: dict = {"gusts": {"std_n": std_n, "correlation_time_s": tau_s}, "dt_s": DT_S}
    for mocap, sigma in MOCAP.items():
        lin = Linearised(G, sigma)
        truth = lin.gust_truth(std_n, tau_s)
        sweep = {}
        for acc in (accel, (LOW_ACCEL,) * 3):
            for d_f in DF_SWEEP:
                Ff, Qf = lin.design(d_f, acc)
                sweep[design_key(d_f, acc)] = {
                    "d_f": d_f,
                    "accel": acc,
                    "no_disturbance": lin.mismatched(Ff, Qf, None),
                    "gusts": lin.mismatched(Ff, Qf, truth),
                }
        # the graph's design with its process noise discretised exactly (Van Loan) instead of
        # the filter's Q (b's random walk as d_f^2 dt G G^T on b alone)
        Ff, _ = lin.design(cfg.disturbance_force_density, accel)
        Qc = np.zeros_like(Ff)
        n = model.n_q
        Qc[n : 2 * n, n : 2 * n] = np.diag(
            [accel[0] ** 2] * 3 + [accel[1] ** 2] * 3 + [accel[2] ** 2] * (n - 6)
        )
        Qc[2 * n :, 2 * n :] = cfg.disturbance_force_density**2 * G.dot(G.T)
        A = np.zeros_like(Ff)
        A[:n, n : 2 * n] = np.eye(n)
        A[n : 2 * n, 2 * n :] = np.eye(n)
        Fv, Qv = van_loan(A, Qc, DT_S)
        van = {
            "no_disturbance": lin.mismatched(Fv, Qv, None),
            "gusts": lin.mismatched(Fv, Qv, truth),
        }
        res[mocap] = {
            "graph_design_van_loan_q": van,
            "sigma": sigma,
            "floor_gusts": lin.floor(std_n, tau_s),
            "design_sweep_d_f": sweep,
        }
    res["design_white_accel"] = accel
    res["graph_d_f"] = cfg.disturbance_force_density
    res["bench_model_plant"] = bench_rows("")
    res["bench_paper_profile"] = bench_rows("_sim")
    if args.measure:
        res["measured_paper_profile"] = measure(args.duration)
    res["wall_s"] = time.time() - t_start
    res["machine"] = machine()

    def fmt(d):
        return " / ".join(f"{d[g]:.2f}" for g in GROUPS)

    b, s = res["bench_model_plant"], res["bench_paper_profile"]
    lines = [
        "# bench_estimator_floor",
        "",
        f"`python benchmarks/bench_estimator_floor.py {' '.join(sys.argv[1:])}`",
        "",
        f"{res['machine']['time_utc']}, {res['machine']['cpus']} CPUs, load (1 min) "
        f"{res['machine']['load_avg_1min']:.1f}; wall {res['wall_s']:.0f} s. Velocity error "
        "linear [mm/s] / angular [deg/s] / joint [deg/s] (bench_estimator's RMSE groups). The "
        f"paper profile's gusts: {std_n} N per drone and axis, {tau_s} s correlation. "
        f"Linearised at the nominal configuration, dt {DT_S} s. Design: the estimator's "
        f"structure with white accelerations {accel} and force-shaped d_f.",
        "",
        "| | bench MOCAP (1 mm, 0.5 deg, 0.7 deg) | MOCAP fit (0.74 mm, 0.077 deg, 0.09 deg) |",
        "|---|---|---|",
        f"| floor on the gusts (best linear estimator) | {fmt(res['bench']['floor_gusts'])} | "
        f"{fmt(res['fit']['floor_gusts'])} |",
    ]
    for k, rb in res["bench"]["design_sweep_d_f"].items():
        rf = res["fit"]["design_sweep_d_f"][k]
        graph = rb["d_f"] == cfg.disturbance_force_density and rb["accel"] == accel
        lines.append(
            f"| {k}{' (the graph’s)' if graph else ''}: no disturbance; gusts | "
            f"{fmt(rb['no_disturbance'])}; {fmt(rb['gusts'])} | {fmt(rf['no_disturbance'])}; "
            f"{fmt(rf['gusts'])} |"
        )
    vb, vf = res["bench"]["graph_design_van_loan_q"], res["fit"]["graph_design_van_loan_q"]
    lines += [
        f"| the graph's with Van Loan's Q: no disturbance; gusts | {fmt(vb['no_disturbance'])}; "
        f"{fmt(vb['gusts'])} | {fmt(vf['no_disturbance'])}; {fmt(vf['gusts'])} |",
        "",
    ]
    if b and s:
        half_b = {g: 0.5 * b["cv_tuned"][g] for g in GROUPS}
        half_s = {g: 0.5 * s["cv_tuned"][g] for g in GROUPS}
        fl = res["bench"]["floor_gusts"]
        sw = res["bench"]["design_sweep_d_f"]
        res["designs_meeting_model_plant_bound"] = [
            k for k, r in sw.items() if all(r["no_disturbance"][g] <= half_b[g] for g in GROUPS)
        ]
        res["designs_meeting_paper_profile_bound"] = [
            k for k, r in sw.items() if all(r["gusts"][g] <= half_s[g] for g in GROUPS)
        ]
        res["floor_meets_paper_profile_target"] = {g: fl[g] <= half_s[g] for g in GROUPS}
        lines += [
            "Designs whose bound meets 0.5x the CV on the model plant (no disturbance): "
            f"{res['designs_meeting_model_plant_bound'] or 'none'}; on the paper profile "
            f"(gusts): {res['designs_meeting_paper_profile_bound'] or 'none'}; the floor "
            f"itself meets it there: {res['floor_meets_paper_profile_target']}.",
            "",
        ]
        lines += [
            f"bench_estimator (results of {b['time_utc']} and {s['time_utc']}, bench MOCAP): "
            f"model plant CV tuned {fmt(b['cv_tuned'])}, target 0.5x {fmt(half_b)}, the "
            f"graph's filter {fmt(b['model'])}; paper profile CV tuned {fmt(s['cv_tuned'])}, "
            f"target 0.5x {fmt(half_s)}, the graph's filter {fmt(s['model'])}. The floor over "
            "the paper profile's CV: "
            + " / ".join(f"{fl[g] / s['cv_tuned'][g]:.2f}" for g in GROUPS)
            + ".",
            "",
        ]
    if args.measure:
        lines += ["Measured, paper profile, seed 0, the graph's filter fed:", ""]
        for name, r in res["measured_paper_profile"].items():
            ratio = (
                " (over CV " + " / ".join(f"{r[g] / s['cv_tuned'][g]:.2f}" for g in GROUPS) + ")"
                if s
                else ""
            )
            lines.append(f"- {name.replace('_', ' ')}: {fmt(r)}{ratio}")
        lines.append("")
    write_results("bench_estimator_floor", res, "\n".join(lines))


if __name__ == "__main__":
    main()
