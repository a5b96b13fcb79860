"""Pre-flight feasibility check (the thrust analysis the paper leaves to future work, section 5.5).

Along the whole reference, the nominal model gives the drone forces that realise it exactly:
alpha_f = J^-T (M dv_d + c(q_d, v_d)) (eq. 29/30 with dv_q = the reference acceleration). Each
drone's required thrust |alpha_f,i| is compared with its limits from the robot description; the
margin to the maximum over time, its minimum (when, which drone) and every violation are reported.
Along the same samples the drones must stay clear of each other: two drones whose centres come
closer than the sum of their reaches (arm + rotor radius: frame and rotor disc) collide, and
one sits in the other's propeller wash. The controller refuses to start a trajectory that is
not feasible.

CLI: ``fpr_feasibility --robot 3dsr --trajectory default [--dt 0.02] [--margin 0] [--json out]``
(also ``python -m fpr_controller.feasibility``); exit code 0 feasible, 1 not feasible.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass

import numpy as np

from fpr_model.model import FprModel, SingularConfigurationError
from fpr_model.trajectory import Trajectory


@dataclass
class FeasibilityReport:
    """times_s (m,) on the trajectory's clock; thrust_n (m, n) required; margin_n (m, n) =
    max_thrust - thrust (negative = beyond the limit); low_margin_n (m, n) = thrust - min."""

    robot: str
    trajectory: str
    drone_names: list[str]
    times_s: np.ndarray
    thrust_n: np.ndarray
    margin_n: np.ndarray
    low_margin_n: np.ndarray
    max_thrust_n: np.ndarray
    required_margin_n: float
    cond_j: np.ndarray
    singular_at_s: float | None = None
    #: (m,) smallest gap between two drones' reaches [m] (centre distance - reach_i - reach_j,
    #: negative: they overlap) and the pair (i, j) it is between, per sample
    clearance_m: np.ndarray | None = None
    clearance_pair: np.ndarray | None = None

    @property
    def worst_index(self) -> tuple[int, int]:
        k, i = np.unravel_index(int(np.argmin(self.margin_n)), self.margin_n.shape)
        return int(k), int(i)

    @property
    def feasible(self) -> bool:
        return (
            self.singular_at_s is None
            and bool(np.all(self.margin_n >= self.required_margin_n))
            and bool(np.all(self.low_margin_n >= 0.0))
            and self.collision() is None
        )

    def collision(self) -> tuple[str, str, float, float] | None:
        """(drone, drone, time [s], overlap [m]) where two drones overlap most; None if never."""
        if self.clearance_m is None or self.clearance_m.size == 0:
            return None
        k = int(np.argmin(self.clearance_m))
        if self.clearance_m[k] >= 0.0:
            return None
        i, j = (int(x) for x in self.clearance_pair[k])
        return (
            self.drone_names[i],
            self.drone_names[j],
            float(self.times_s[k]),
            float(-self.clearance_m[k]),
        )

    def violations(self) -> list[tuple[str, float, float, float]]:
        """(drone, first time [s], last time [s], worst required thrust [N]) per drone whose
        margin falls below the required one."""
        out = []
        for i, name in enumerate(self.drone_names):
            bad = np.flatnonzero(self.margin_n[:, i] < self.required_margin_n)
            if bad.size:
                out.append(
                    (
                        name,
                        float(self.times_s[bad[0]]),
                        float(self.times_s[bad[-1]]),
                        float(self.thrust_n[bad, i].max()),
                    )
                )
        return out

    def refusal(self) -> str | None:
        """None when feasible; else one sentence naming the drone, the time and the missing
        margin of the worst violation (what the director says when it refuses to arm)."""
        if self.feasible:
            return None
        head = f"trajectory {self.trajectory!r} on robot {self.robot!r}"
        if self.singular_at_s is not None:
            return f"{head}: J is singular at t = {self.singular_at_s:.2f} s"
        if (hit := self.collision()) is not None:
            a, b, t, over = hit
            return (
                f"{head}: {a} and {b} overlap by {over:.3f} m at t = {t:.2f} s (their centres "
                "closer than the sum of their arm + rotor radius)"
            )
        short = self.required_margin_n - self.margin_n  # > 0: missing margin [N]
        k, i = np.unravel_index(int(np.argmax(short)), short.shape)
        if short[k, i] > 0.0:
            return (
                f"{head}: {self.drone_names[i]} needs {self.thrust_n[k, i]:.2f} N at "
                f"t = {self.times_s[k]:.2f} s, {short[k, i]:.2f} N of margin missing (limit "
                f"{self.max_thrust_n[i]:.2f} N, required margin {self.required_margin_n:.2f} N)"
            )
        k, i = np.unravel_index(int(np.argmin(self.low_margin_n)), self.low_margin_n.shape)
        return (
            f"{head}: {self.drone_names[i]} needs {self.thrust_n[k, i]:.2f} N at "
            f"t = {self.times_s[k]:.2f} s, {-self.low_margin_n[k, i]:.2f} N below its minimum"
        )

    def summary(self) -> dict:
        k, i = self.worst_index
        per_drone = {}
        for j, name in enumerate(self.drone_names):
            kk = int(np.argmin(self.margin_n[:, j]))
            per_drone[name] = {
                "max_thrust_required_n": float(self.thrust_n[kk, j]),
                "at_time_s": float(self.times_s[kk]),
                "min_margin_n": float(self.margin_n[kk, j]),
                "min_thrust_required_n": float(self.thrust_n[:, j].min()),
                "limit_n": float(self.max_thrust_n[j]),
            }
        return {
            "robot": self.robot,
            "trajectory": self.trajectory,
            "feasible": self.feasible,
            "required_margin_n": self.required_margin_n,
            "worst": {
                "drone": self.drone_names[i],
                "time_s": float(self.times_s[k]),
                "thrust_n": float(self.thrust_n[k, i]),
                "margin_n": float(self.margin_n[k, i]),
                "margin_fraction": float(self.margin_n[k, i] / self.max_thrust_n[i]),
            },
            "per_drone": per_drone,
            "violations": [
                {"drone": d, "from_s": a, "to_s": b, "worst_thrust_n": w}
                for d, a, b, w in self.violations()
            ],
            "max_cond_j": float(np.max(self.cond_j)),
            "singular_at_s": self.singular_at_s,
            "min_clearance_m": None
            if self.clearance_m is None or self.clearance_m.size == 0
            else float(np.min(self.clearance_m)),
        }

    def message(self) -> str:
        s = self.summary()
        w = s["worst"]
        head = (
            f"{self.trajectory} on {self.robot}: smallest thrust margin {w['margin_n']:.2f} N "
            f"({100 * w['margin_fraction']:.1f} % of the limit) on {w['drone']} at "
            f"t = {w['time_s']:.2f} s (needs {w['thrust_n']:.2f} N)"
        )
        if self.singular_at_s is not None:
            return f"NOT FEASIBLE: J singular at t = {self.singular_at_s:.2f} s; " + head
        if self.feasible:
            return "feasible: " + head
        parts = [
            f"{d} needs up to {wt:.2f} N between t = {a:.2f} and {b:.2f} s"
            for d, a, b, wt in self.violations()
        ]
        if np.any(self.low_margin_n < 0.0):
            k, i = np.unravel_index(int(np.argmin(self.low_margin_n)), self.low_margin_n.shape)
            parts.append(
                f"{self.drone_names[i]} needs less than its minimum thrust at "
                f"t = {self.times_s[k]:.2f} s"
            )
        if (hit := self.collision()) is not None:
            parts.append(f"{hit[0]} and {hit[1]} overlap by {hit[3]:.3f} m at t = {hit[2]:.2f} s")
        return "NOT FEASIBLE: " + "; ".join(parts) + "; " + head


def check_trajectory(
    model: FprModel,
    trajectory: Trajectory,
    *,
    dt_s: float = 0.02,
    required_margin_n: float = 0.0,
    max_cond: float = 1.0e4,
) -> FeasibilityReport:
    """Run the inverse dynamics along the reference every dt_s (and at every waypoint)."""
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    t0 = trajectory.start_s
    times = np.unique(
        np.concatenate(
            [
                np.arange(0.0, trajectory.duration_s, dt_s),
                [trajectory.duration_s],
                trajectory.waypoint_times_s - t0,
            ]
        )
    )
    n = model.n
    thrust = np.empty((len(times), n))
    cond = np.empty(len(times))
    singular_at = None
    reach = np.array([d.arm_length_m + d.rotor_diameter_m / 2 for d in model.description.drones])
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)], dtype=int).reshape(-1, 2)
    clearance = np.full(len(times), np.inf)
    closest = np.zeros((len(times), 2), dtype=int)
    for k, t in enumerate(times):
        s = trajectory.sample(t0 + t)
        ev = model.evaluate(s.q, s.v)
        if len(pairs):
            d = np.linalg.norm(ev.xi[pairs[:, 0]] - ev.xi[pairs[:, 1]], axis=1)
            gap = d - reach[pairs[:, 0]] - reach[pairs[:, 1]]
            m = int(np.argmin(gap))
            clearance[k], closest[k] = gap[m], pairs[m]
        try:
            cond[k] = model.check_jacobian(ev.J, max_cond).cond
            f = model.inverse_dynamics(ev, s.dv, max_cond=max_cond)
        except SingularConfigurationError as exc:
            cond[k] = exc.cond
            thrust[k] = np.inf
            singular_at = float(t) if singular_at is None else singular_at
            continue
        thrust[k] = np.linalg.norm(f.reshape(n, 3), axis=1)
    return FeasibilityReport(
        robot=model.description.name,
        trajectory=trajectory.name,
        drone_names=[d.name for d in model.description.drones],
        times_s=times,
        thrust_n=thrust,
        margin_n=model.max_thrust_n[None, :] - thrust,
        low_margin_n=thrust - model.min_thrust_n[None, :],
        max_thrust_n=model.max_thrust_n.copy(),
        required_margin_n=float(required_margin_n),
        cond_j=cond,
        singular_at_s=singular_at,
        clearance_m=clearance,
        clearance_pair=closest,
    )


def preflight(robot: str, trajectory: str, required_margin_n: float = 0.0) -> FeasibilityReport:
    """The check the director runs before arming: the robot (name or path) and the trajectory
    (fpr_model.manoeuvre.robot_trajectory's names) the graph flies, every 50 ms."""
    from fpr_model.description import load_description
    from fpr_model.manoeuvre import robot_trajectory

    model = FprModel(load_description(robot))
    traj = robot_trajectory(trajectory, model.description)
    return check_trajectory(model, traj, dt_s=0.05, required_margin_n=required_margin_n)


def main(argv: list[str] | None = None) -> int:
    from fpr_model.description import DescriptionError, load_description
    from fpr_model.manoeuvre import robot_trajectory
    from fpr_model.trajectory import TrajectoryError

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="3dsr", help="robot description (name or path)")
    ap.add_argument(
        "--trajectory",
        default="default",
        help="trajectory: default (the robot's), generic, generic_short, a name or a path",
    )
    ap.add_argument("--dt", type=float, default=0.02, help="sampling step [s]")
    ap.add_argument("--margin", type=float, default=0.0, help="required thrust margin [N]")
    ap.add_argument("--json", default=None, help="write the summary (and time series) here")
    args = ap.parse_args(argv)
    try:
        model = FprModel(load_description(args.robot))
        traj = robot_trajectory(args.trajectory, model.description)
    except (DescriptionError, TrajectoryError, OSError) as exc:
        # the message names the file and the field: one line, no traceback
        print(f"fpr_feasibility: {exc}", file=sys.stderr)
        return 2
    rep = check_trajectory(model, traj, dt_s=args.dt, required_margin_n=args.margin)
    s = rep.summary()
    print(rep.message())
    print(
        f"{'drone':>10} {'max req. [N]':>13} {'at t [s]':>9} {'min margin [N]':>15} "
        f"{'min req. [N]':>13} {'limit [N]':>10}"
    )
    for name, d in s["per_drone"].items():
        print(
            f"{name:>10} {d['max_thrust_required_n']:13.2f} {d['at_time_s']:9.2f} "
            f"{d['min_margin_n']:15.2f} {d['min_thrust_required_n']:13.2f} {d['limit_n']:10.1f}"
        )
    if args.json:
        out = dict(s)
        out["series"] = {"times_s": rep.times_s.tolist(), "thrust_n": rep.thrust_n.tolist()}
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0 if rep.feasible else 1


if __name__ == "__main__":
    sys.exit(main())
