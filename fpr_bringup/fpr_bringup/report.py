"""Flight report from a bag: the paper's Fig. 8 (reference vs tracked), Fig. 9 (errors), Fig. 10
(drone thrusts with the thrust limit) as PNG, and the Table 3 metrics (mean and max absolute
tracking error per coordinate) as Markdown and JSON beside the paper's Table 3.

Works on any rosbag2 bag holding the topics of docs/interfaces.md (a simulated flight recorded by
fpr_record, or a real one recorded with `ros2 bag record`), for any robot description (n legs,
any joints):
- reference: /fpr/reference (fpr_msgs/Reference);
- tracked:   /fpr/ground_truth/state (simulation) or /fpr/state (the estimate), fpr_msgs/State;
  `--tracked auto` (default) takes the ground truth when the bag has it, else the estimate;
- thrusts:   /fpr/controller/diagnostics thrust_n, else each /fpr/drone<k>/command thrust_n.

Time is the messages' header stamps. The reference is interpolated at the tracked stamps inside
the reference's time span (linearly; orientation by slerp), so both series need not share a rate.
That span is the trajectory's: from the last reference sample before its clock runs to the first
one at its final time (a controller publishes the final sample on while the flight lands).

Errors (tracked minus reference):
- position x, y, z [m]: xi_p - xi_p_ref, world frame;
- orientation roll, pitch, yaw [deg]: the roll/pitch/yaw angles (R = Rz(yaw) Ry(pitch) Rx(roll),
  fpr_model.quaternion.quat_to_rpy) of the error rotation h_err = h_ref^-1 o h_p, i.e. the
  tracked platform attitude expressed in the reference platform frame. It is zero iff the
  attitudes agree, has no wrap-around at ±180°, and for small errors equals the rotation-vector
  error about the reference platform's axes (not the difference of the two rpy triples, which is
  ill-defined near pitch ±90° and wraps);
- joints [deg] (revolute/universal/spherical coordinates) or [m] (prismatic): q - q_ref.
Table 3: mean |e| and max |e| over the samples; the paper's columns beside them only for a robot
the paper measured (the 3-DSR layout: three drones, one revolute joint each).

Figures: Fig. 8's angles are unwrapped (a yaw turn through 180 deg is drawn through it), the
tracked ones on the reference's branch. Fig. 10 draws the whole bag with the bring-up (before
the trajectory's window) and the landing (after it) shaded, the limit line above the curves
and the legend outside the axes; the JSON's thrust block (maximum, minimum, fraction at the
limit) covers the trajectory's window only, the bring-up's and the landing's maxima apart.

Continuity: a recorder that cannot keep up loses samples without a trace in the bag (a reader
queue that overflows drops the oldest), and errors between the samples left are not measured.
For the reference and the tracked series inside the measured span the report gives the median
interval, the longest one and how many exceed GAP_FACTOR x the median (`continuity` in the JSON,
a warning in the Markdown and on stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fpr_bringup.bag import BagError, BagReader, recover_bag, stamp_ns
from fpr_model import quaternion as quat
from fpr_model.description import RobotDescription, load_description

REFERENCE_TOPIC = "/fpr/reference"
ESTIMATE_TOPIC = "/fpr/state"
GROUND_TRUTH_TOPIC = "/fpr/ground_truth/state"
DIAGNOSTICS_TOPIC = "/fpr/controller/diagnostics"

# Six et al. 2021, Table 3 (real flight of the 3-DSR): coordinate -> (mean |e|, max |e|), in m
# for positions and degrees for angles.
PAPER_TABLE3: dict[str, tuple[float, float]] = {
    "x": (0.021, 0.17),
    "y": (0.0227, 0.16),
    "z": (0.039, 0.28),
    "roll": (7.25, 42.73),
    "pitch": (5.08, 21.56),
    "yaw": (7.99, 60.54),
    "q1": (4.79, 18.99),
    "q2": (4.04, 18.96),
    "q3": (4.04, 15.77),
}
#: the flight graph's `autopilot` values (config/graph/flight.yaml) -> what flew the drones
AUTOPILOTS: dict[str, str] = {
    "emulated": "fpr_sim's emulated PX4",
    "px4_sitl": "real PX4 firmware, PX4 SITL in lockstep with fpr_sim",
}
#: an interval between two samples longer than this many median intervals counts as a gap
GAP_FACTOR = 3.0


def continuity(t_s: np.ndarray, factor: float = GAP_FACTOR) -> dict[str, float | int]:
    """Sampling continuity of sorted stamps `t_s` [s]: median and longest interval [s], the
    number of intervals longer than `factor` x the median (gaps), and the time they span [s].
    Repeated stamps count once (an estimator may publish twice for one time)."""
    t_s = np.unique(np.asarray(t_s, dtype=float))
    if t_s.size < 2:
        raise ValueError(f"continuity needs at least 2 stamps, got {t_s.size}")
    dt = np.diff(t_s)
    med = float(np.median(dt))
    gaps = dt > factor * med if med > 0.0 else np.zeros(dt.shape, dtype=bool)
    return {
        "samples": int(t_s.size),
        "median_interval_s": med,
        "longest_interval_s": float(dt.max()),
        "gaps": int(gaps.sum()),
        "gap_time_s": float(dt[gaps].sum()),
    }


ORIENTATION_ERROR_DEFINITION = (
    "roll/pitch/yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of the error rotation h_ref^-1 o h "
    "(tracked attitude in the reference platform frame)"
)


class ReportError(ValueError):
    """The bag cannot give a report (the message says what is missing)."""


@dataclass
class PoseSeries:
    """Platform pose and joints over time: t_s (N,) [s], position_m (N, 3) world,
    quat_xyzw (N, 4), joints (N, n_joint_coordinates) [rad or m]."""

    t_s: np.ndarray
    position_m: np.ndarray
    quat_xyzw: np.ndarray
    joints: np.ndarray


@dataclass
class Coordinate:
    name: str  # "x", "roll", or the joint coordinate's name in the description
    unit: str  # "m" | "deg"
    paper_key: str | None  # key of PAPER_TABLE3, None when the paper has no such coordinate


@dataclass
class FlightReport:
    robot: str
    tracked_topic: str
    t0_ns: int  # time origin of the figures: first reference stamp
    coordinates: list[Coordinate]
    t_s: np.ndarray  # tracked stamps used, relative to t0 [s]
    reference: np.ndarray  # (N, n_coords) in display units (m, deg)
    tracked: np.ndarray  # (N, n_coords)
    error: np.ndarray  # (N, n_coords)
    thrust_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    thrust_n: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    thrust_source: str = ""
    max_thrust_n: list[float] = field(default_factory=list)
    drone_names: list[str] = field(default_factory=list)
    #: topic -> continuity() of its stamps inside the measured span (reference and tracked)
    continuity: dict[str, dict[str, float | int]] = field(default_factory=dict)
    #: the trajectory's window on the figures' clock [s]: before it the bring-up, after it the
    #: landing (thrusts there are commanded on the stand or after AUTO.LAND, not flown)
    window_s: tuple[float, float] = (-math.inf, math.inf)
    #: a crashed bag's recovery (fpr_bringup.bag.Recovery.summary()): where its data ends
    recovery: str = ""
    #: the autopilot the drones flew on (an AUTOPILOTS key; "" when not given: a bag alone)
    autopilot: str = ""

    def _thrust_in(self, a: float, b: float) -> np.ndarray:
        keep = (self.thrust_t_s >= a) & (self.thrust_t_s <= b)
        return self.thrust_n[keep]

    def warnings(self) -> list[str]:
        """One line per series with gaps (samples missing from the bag), and a crashed bag's
        recovery first."""
        out = [f"recovered: {self.recovery}"] if self.recovery else []
        for topic, c in self.continuity.items():
            if c["gaps"]:
                out.append(
                    f"{topic}: {c['gaps']} gap(s) longer than {GAP_FACTOR:g} x its median "
                    f"interval ({1e3 * c['median_interval_s']:.1f} ms), {c['gap_time_s']:.2f} s "
                    f"in all, the longest {c['longest_interval_s']:.3f} s: samples are missing "
                    "from the bag and the errors there are not measured"
                )
        return out

    def table3(self) -> list[dict[str, Any]]:
        rows = []
        for i, c in enumerate(self.coordinates):
            e = np.abs(self.error[:, i])
            paper = PAPER_TABLE3.get(c.paper_key) if c.paper_key else None
            rows.append(
                {
                    "coordinate": c.name,
                    "unit": c.unit,
                    "mean_abs_error": float(np.mean(e)),
                    "max_abs_error": float(np.max(e)),
                    "paper_mean_abs_error": paper[0] if paper else None,
                    "paper_max_abs_error": paper[1] if paper else None,
                }
            )
        return rows

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "robot": self.robot,
            "tracked_topic": self.tracked_topic,
            "autopilot": self.autopilot or None,
            "reference_topic": REFERENCE_TOPIC,
            "orientation_error": ORIENTATION_ERROR_DEFINITION,
            "samples": int(len(self.t_s)),
            "time_span_s": [float(self.t_s[0]), float(self.t_s[-1])],
            "table3": self.table3(),
            "paper": "Six et al. 2021, Table 3 (real flight of the 3-DSR)",
            "continuity": self.continuity,
            "warnings": self.warnings(),
        }
        a, b = self.window_s
        inside = self._thrust_in(a, b)
        if inside.size:
            before, after = (
                self._thrust_in(-math.inf, a - 1e-9),
                self._thrust_in(b + 1e-9, math.inf),
            )
            out["thrust"] = {
                "source": self.thrust_source,
                "drones": self.drone_names,
                "max_thrust_limit_n": self.max_thrust_n,
                # over the trajectory's window only: the bring-up and the landing are not flown
                "window_s": [float(a), float(b)],
                "max_commanded_n": [float(v) for v in np.max(inside, axis=0)],
                "min_commanded_n": [float(v) for v in np.min(inside, axis=0)],
                "fraction_at_limit": [
                    float(np.mean(inside[:, k] >= lim - 1e-6))
                    for k, lim in enumerate(self.max_thrust_n)
                ],
                "bring_up_max_commanded_n": [float(v) for v in np.max(before, axis=0)]
                if before.size
                else None,
                "landing_max_commanded_n": [float(v) for v in np.max(after, axis=0)]
                if after.size
                else None,
            }
        return out

    def to_markdown(self) -> str:
        def fmt(v: float | None, unit: str) -> str:
            if v is None:
                return "—"
            return f"{v:.4f}" if unit == "m" else f"{v:.2f}"

        src = "ground truth" if self.tracked_topic == GROUND_TRUTH_TOPIC else "estimate"
        rows = self.table3()
        # the paper's columns only for a robot the paper measured (its 3-DSR)
        paper = any(r["paper_mean_abs_error"] is not None for r in rows)
        lines = [
            f"# Table 3 — tracking errors ({self.robot}, {src} `{self.tracked_topic}` vs "
            f"`{REFERENCE_TOPIC}`)",
            "",
            f"{len(self.t_s)} samples over {self.t_s[-1] - self.t_s[0]:.2f} s. Orientation error: "
            f"{ORIENTATION_ERROR_DEFINITION}."
            + (" Paper: Six et al. 2021, Table 3 (real flight)." if paper else ""),
            "",
            *(
                [f"Autopilot: `{self.autopilot}` ({AUTOPILOTS[self.autopilot]}).", ""]
                if self.autopilot
                else []
            ),
            *([f"**Incomplete bag**: {self.recovery}.", ""] if self.recovery else []),
            "| coordinate | unit | mean abs error | max abs error |"
            + (" paper mean | paper max |" if paper else ""),
            "|---|---|---|---|" + ("---|---|" if paper else ""),
        ]
        for r in rows:
            u = r["unit"]
            lines.append(
                f"| {r['coordinate']} | {u} | {fmt(r['mean_abs_error'], u)} | "
                f"{fmt(r['max_abs_error'], u)} |"
                + (
                    f" {fmt(r['paper_mean_abs_error'], u)} | {fmt(r['paper_max_abs_error'], u)} |"
                    if paper
                    else ""
                )
            )
        warnings = self.warnings()
        if warnings:
            lines += ["", *(f"**Warning**: {w}." for w in warnings)]
        return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# reading the bag


def _pose_series(reader: BagReader, topic: str, n_joints: int) -> PoseSeries:
    t, p, h, j, traj = [], [], [], [], []
    for m in reader.messages([topic]):
        msg = reader.decode(m)
        traj.append(float(getattr(msg, "trajectory_time_s", 0.0)))
        joints = np.asarray(msg.joint_positions, dtype=float)
        if joints.shape != (n_joints,):
            raise ReportError(
                f"{topic}: message with {joints.size} joint positions, the robot description "
                f"has {n_joints} joint coordinates (wrong --robot?)"
            )
        pos, ori = msg.platform.position, msg.platform.orientation
        t.append(stamp_ns(msg.header.stamp))
        p.append((pos.x, pos.y, pos.z))
        h.append((ori.x, ori.y, ori.z, ori.w))
        j.append(joints)
    if len(t) < 2:
        raise ReportError(f"{topic}: {len(t)} message(s) in the bag, need at least 2")
    order = np.argsort(np.asarray(t), kind="stable")
    # a Reference stream starts while the controller waits for its start (trajectory time 0):
    # the flight is measured from the last sample before the trajectory clock runs
    tt = np.asarray(traj)[order]
    started = np.flatnonzero(tt > 0.0)
    if started.size and started[0] > 0:
        order = order[started[0] - 1 :]
        tt = tt[started[0] - 1 :]
    # ... and it goes on holding the final sample after the trajectory ends, while the flight
    # lands: the flight is measured up to the first sample at the trajectory's final time
    if tt.size and tt.max() > 0.0:
        order = order[: int(np.flatnonzero(tt >= tt.max())[0]) + 1]
    hq = np.asarray(h, dtype=float)[order]
    norms = np.linalg.norm(hq, axis=1)
    if np.any(~np.isfinite(norms)) or np.any(np.abs(norms - 1.0) > 1e-3):
        raise ReportError(f"{topic}: platform orientation is not a unit quaternion in some samples")
    return PoseSeries(
        t_s=np.asarray(t, dtype=np.int64)[order],  # ns for now; made relative later
        position_m=np.asarray(p, dtype=float)[order],
        quat_xyzw=hq / norms[:, None],
        joints=np.asarray(j, dtype=float).reshape(len(t), n_joints)[order],
    )


def _thrusts(reader: BagReader, n_drones: int) -> tuple[np.ndarray, np.ndarray, str]:
    """(stamps [ns] (M,), thrust_n (M, n_drones), source topic(s)); empty when none."""
    topics = reader.topics
    if DIAGNOSTICS_TOPIC in topics:
        t, f = [], []
        for m in reader.messages([DIAGNOSTICS_TOPIC]):
            d = reader.decode(m)
            thr = np.asarray(d.thrust_n, dtype=float)
            if thr.shape == (n_drones,):
                t.append(stamp_ns(d.header.stamp))
                f.append(thr)
        if t:
            return np.asarray(t), np.asarray(f), DIAGNOSTICS_TOPIC
    cmd_topics = [f"/fpr/drone{k + 1}/command" for k in range(n_drones)]
    if all(c in topics for c in cmd_topics):
        # one series per drone, sampled at drone 1's stamps (zero-order hold of the others)
        series = []
        for c in cmd_topics:
            pts = sorted(
                (stamp_ns(d.header.stamp), float(d.thrust_n))
                for d in (reader.decode(m) for m in reader.messages([c]))
            )
            series.append(np.asarray(pts, dtype=float).reshape(-1, 2))
        base = series[0][:, 0]
        cols = []
        for s in series:
            idx = np.clip(np.searchsorted(s[:, 0], base, side="right") - 1, 0, len(s) - 1)
            cols.append(s[idx, 1])
        return base.astype(np.int64), np.stack(cols, axis=1), ", ".join(cmd_topics)
    return np.zeros(0, dtype=np.int64), np.zeros((0, n_drones)), ""


def slerp_at(t_ref: np.ndarray, h_ref: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of the series (t_ref, h_ref) at times t (inside t_ref's
    span), by slerp between neighbouring samples on the short way."""
    idx = np.clip(np.searchsorted(t_ref, t, side="right") - 1, 0, len(t_ref) - 2)
    out = np.empty((len(t), 4))
    for n, (i, tt) in enumerate(zip(idx, t, strict=True)):
        dt = t_ref[i + 1] - t_ref[i]
        s = 0.0 if dt <= 0 else (tt - t_ref[i]) / dt
        h0 = h_ref[i]
        rel = quat.hamilton(quat.conjugate(h0), h_ref[i + 1])
        out[n] = quat.normalized(quat.hamilton(h0, quat.exp_map(s * quat.log_map(rel))))
    return out


def orientation_error_rpy(h_ref: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(N, 3) roll/pitch/yaw [rad] of h_ref^-1 o h for (N, 4) quaternion arrays (module doc)."""
    return np.array(
        [
            quat.quat_to_rpy(quat.hamilton(quat.conjugate(a), b))
            for a, b in zip(h_ref, h, strict=True)
        ]
    ).reshape(-1, 3)


def _coordinates(desc: RobotDescription) -> list[Coordinate]:
    units = []
    for leg in desc.legs:
        for el in leg.chain:
            units += ["m" if el.joint.linear else "deg"] * el.joint.dofs
    names = desc.joint_names
    # the paper's Table 3 is its 3-DSR's: three drones on one revolute joint each (q1..q3);
    # another robot gets no paper columns
    paper_legs = len(names) == 3 and desc.n_drones == 3 and units == ["deg"] * 3
    coords = [
        Coordinate(n, u, n if paper_legs else None)
        for n, u in (("x", "m"), ("y", "m"), ("z", "m"), ("roll", "deg"), ("pitch", "deg"))
    ]
    coords.append(Coordinate("yaw", "deg", "yaw" if paper_legs else None))
    for i, (n, u) in enumerate(zip(names, units, strict=True)):
        coords.append(Coordinate(n, u, f"q{i + 1}" if paper_legs else None))
    return coords


def _tracked_topic(tracked: str, topics) -> str:
    """The topic the report measures: "auto" (the ground truth when the bag has it, else the
    estimate), "ground_truth" or "estimate"."""
    if tracked == "auto":
        return GROUND_TRUTH_TOPIC if GROUND_TRUTH_TOPIC in topics else ESTIMATE_TOPIC
    if tracked == "ground_truth":
        return GROUND_TRUTH_TOPIC
    if tracked == "estimate":
        return ESTIMATE_TOPIC
    raise ReportError(f"--tracked must be auto|ground_truth|estimate, not {tracked!r}")


def build_report(
    bag: str | Path,
    robot: str | Path = "3dsr",
    tracked: str = "auto",
) -> FlightReport:
    """Read a bag and compute the report's series and metrics (see the module docstring).
    tracked: "auto" | "ground_truth" | "estimate"."""
    desc = load_description(robot)
    nj = desc.n_joint_coordinates
    try:
        reader = BagReader(bag)
    except BagError as exc:
        raise ReportError(str(exc)) from exc
    with reader:
        topics = reader.topics
        if REFERENCE_TOPIC not in topics:
            raise ReportError(f"{bag}: no {REFERENCE_TOPIC} in the bag (topics: {sorted(topics)})")
        tracked_topic = _tracked_topic(tracked, topics)
        if tracked_topic not in topics:
            raise ReportError(f"{bag}: no {tracked_topic} in the bag (topics: {sorted(topics)})")
        ref = _pose_series(reader, REFERENCE_TOPIC, nj)
        trk = _pose_series(reader, tracked_topic, nj)
        thr_t, thr, thr_src = _thrusts(reader, desc.n_drones)

    t0 = int(ref.t_s[0])
    tr = (ref.t_s - t0) / 1e9
    tt = (trk.t_s - t0) / 1e9
    keep = (tt >= tr[0]) & (tt <= tr[-1])
    if keep.sum() < 2:
        raise ReportError(
            f"{tracked_topic} and {REFERENCE_TOPIC} do not overlap in time "
            f"(reference {tr[0]:.3f}..{tr[-1]:.3f} s, tracked {tt[0]:.3f}..{tt[-1]:.3f} s)"
        )
    tt = tt[keep]
    pos = trk.position_m[keep]
    h = trk.quat_xyzw[keep]
    q = trk.joints[keep]
    ref_pos = np.stack([np.interp(tt, tr, ref.position_m[:, k]) for k in range(3)], axis=1)
    ref_q = np.stack([np.interp(tt, tr, ref.joints[:, k]) for k in range(nj)], axis=1).reshape(
        len(tt), nj
    )
    ref_h = slerp_at(tr, ref.quat_xyzw, tt)

    coords = _coordinates(desc)
    scale_j = np.array([1.0 if c.unit == "m" else 180.0 / math.pi for c in coords[6:]])
    # the figures' angles unwrapped (a yaw turn through 180 deg is drawn through it, not as a
    # jump to -180), the tracked ones on the reference's branch
    rpy_ref = np.unwrap(np.array([quat.quat_to_rpy(x) for x in ref_h]), axis=0)
    rpy_trk = np.array([quat.quat_to_rpy(x) for x in h])
    rpy_trk = rpy_ref + (rpy_trk - rpy_ref + math.pi) % (2.0 * math.pi) - math.pi
    reference = np.hstack([ref_pos, np.degrees(rpy_ref), ref_q * scale_j])
    tracked_v = np.hstack([pos, np.degrees(rpy_trk), q * scale_j])
    error = np.hstack(
        [pos - ref_pos, np.degrees(orientation_error_rpy(ref_h, h)), (q - ref_q) * scale_j]
    )
    in_span = (tr >= tt[0]) & (tr <= tt[-1])
    sampling = {tracked_topic: continuity(tt)}
    if in_span.sum() >= 2:
        sampling[REFERENCE_TOPIC] = continuity(tr[in_span])
    return FlightReport(
        robot=desc.name,
        tracked_topic=tracked_topic,
        t0_ns=t0,
        coordinates=coords,
        t_s=tt,
        reference=reference,
        tracked=tracked_v,
        error=error,
        thrust_t_s=(thr_t - t0) / 1e9 if thr_t.size else np.zeros(0),
        thrust_n=thr,
        thrust_source=thr_src,
        max_thrust_n=[float(d.max_thrust_n) for d in desc.drones],
        drone_names=[d.name for d in desc.drones],
        continuity=sampling,
        window_s=(float(tr[0]), float(tr[-1])),
    )


# --------------------------------------------------------------------------------------------
# figures


def _grid(n: int) -> tuple[int, int]:
    cols = 3
    return math.ceil(n / cols), cols


def _label(c: Coordinate, what: str = "") -> str:
    return f"{what}{c.name} [{c.unit}]"


def write_figures(rep: FlightReport, out: Path) -> list[Path]:
    """fig8_tracking.png, fig9_errors.png, fig10_thrusts.png (when thrusts exist) in `out`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    n = len(rep.coordinates)
    rows, cols = _grid(n)
    for name, title, draw in (
        ("fig8_tracking.png", "reference (dashed) and tracked (solid)", "track"),
        ("fig9_errors.png", "tracking errors (tracked - reference)", "error"),
    ):
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.6 * rows), sharex=True)
        axes = np.atleast_1d(axes).ravel()
        for i, c in enumerate(rep.coordinates):
            ax = axes[i]
            if draw == "track":
                ax.plot(rep.t_s, rep.reference[:, i], "--", color="tab:red", lw=1.2, label="ref")
                ax.plot(rep.t_s, rep.tracked[:, i], "-", color="tab:blue", lw=1.0, label="tracked")
                ax.set_ylabel(_label(c))
            else:
                ax.plot(rep.t_s, rep.error[:, i], "-", color="tab:blue", lw=1.0)
                ax.axhline(0.0, color="k", lw=0.5)
                ax.set_ylabel(_label(c, "e_"))
            ax.grid(True, alpha=0.3)
        for ax in axes[n:]:
            ax.set_visible(False)
        for ax in axes[max(0, n - cols) : n]:
            ax.set_xlabel("t [s]")
            ax.xaxis.set_tick_params(labelbottom=True)  # above a hidden panel too
        axes[0].legend(loc="best", fontsize=8) if draw == "track" else None
        src = rep.tracked_topic
        fig.suptitle(f"{rep.robot}: {title}; tracked = {src}")
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    if rep.thrust_n.size:
        fig, ax = plt.subplots(figsize=(10, 4))
        a, b = rep.window_s
        t_lo, t_hi = float(rep.thrust_t_s.min()), float(rep.thrust_t_s.max())
        # the bring-up (on the stand) and the landing (after AUTO.LAND) are marked, not measured
        if t_lo < a:
            ax.axvspan(t_lo, a, color="0.85", lw=0, label="bring-up (not in Table 3)")
        if t_hi > b:
            ax.axvspan(
                b, t_hi, color="tab:orange", alpha=0.2, lw=0, label="landing (not in Table 3)"
            )
        for k, dname in enumerate(rep.drone_names):
            ax.plot(rep.thrust_t_s, rep.thrust_n[:, k], lw=1.0, label=dname)
        for lim in sorted(set(rep.max_thrust_n)):
            ax.axhline(lim, color="k", ls="--", lw=1.2, label=f"max thrust {lim:g} N")
        top = max(max(rep.max_thrust_n), float(np.nanmax(rep.thrust_n)))
        ax.set_ylim(top=top + 0.08 * max(top, 1.0))  # the limit line never on the frame
        ax.set_xlabel("t [s]")
        ax.set_ylabel("thrust [N]")
        ax.grid(True, alpha=0.3)
        # outside the axes: a legend inside hid the limit line
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
        ax.set_title(f"{rep.robot}: drone thrusts ({rep.thrust_source})")
        fig.tight_layout()
        p = out / "fig10_thrusts.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def write_report(rep: FlightReport, out: str | Path) -> dict[str, Path]:
    """Write figures, table3.md and table3.json into `out` (created); returns name -> path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {p.name: p for p in write_figures(rep, out)}
    (out / "table3.md").write_text(rep.to_markdown())
    (out / "table3.json").write_text(json.dumps(rep.to_json(), indent=2) + "\n")
    files["table3.md"] = out / "table3.md"
    files["table3.json"] = out / "table3.json"
    return files


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="fpr_report",
        description="Fig. 8-10 and Table 3 of Six et al. 2021 from a rosbag2 bag of a flight.",
    )
    ap.add_argument("bag", help="rosbag2 bag directory (MCAP or SQLite3 storage)")
    ap.add_argument("--out", default="report", help="output directory (default: ./report)")
    ap.add_argument("--robot", default="3dsr", help="robot description name or YAML path")
    ap.add_argument(
        "--tracked",
        default="auto",
        choices=["auto", "ground_truth", "estimate"],
        help="compare the reference with the ground truth (simulation) or the estimate; "
        "auto = ground truth when the bag has it",
    )
    ap.add_argument(
        "--autopilot",
        default="",
        choices=["", *AUTOPILOTS],
        help="what flew the drones (the flight graph's `autopilot`; tools/fly passes it), "
        "named in the Markdown and the JSON",
    )
    ap.add_argument(
        "--video",
        action="store_true",
        help="also render the flight into <out>/flight.mp4 (fpr_viz.video; tools/fly does)",
    )
    ap.add_argument("--video-fps", type=float, default=25.0, help="frames per simulated second")
    # rclpy-style launchers append --ros-args; accept and ignore them
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in argv:
        argv = argv[: argv.index("--ros-args")]
    args = ap.parse_args(argv)
    bag, recovered = args.bag, None
    if Path(bag).is_dir() and not (Path(bag) / "metadata.yaml").exists():
        # a recorder killed in flight: report on what its MCAP file holds, and say so
        try:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            recovered = recover_bag(bag, Path(args.out) / "recovered_bag")
        except (BagError, OSError) as exc:
            print(f"fpr_report: {bag}: cannot recover the unclosed bag: {exc}", file=sys.stderr)
            return 2
        print(f"fpr_report: {bag}: {recovered.summary()}", file=sys.stderr)
        bag = str(recovered.path)
    try:
        rep = build_report(bag, args.robot, args.tracked)
    except (ReportError, FileNotFoundError, ValueError) as exc:
        print(f"fpr_report: {exc}", file=sys.stderr)
        return 2
    if recovered is not None:
        rep.recovery = recovered.summary()
    rep.autopilot = args.autopilot
    files = write_report(rep, args.out)
    print(rep.to_markdown())
    for w in rep.warnings():
        print(f"fpr_report: warning: {w}", file=sys.stderr)
    print("wrote " + ", ".join(str(p) for p in files.values()))
    if args.video:
        return _video(args.bag, Path(args.out) / "flight.mp4", args.robot, args.video_fps)
    return 0


def _video(bag: str, out: Path, robot: str, fps: float) -> int:
    """The report's video (fpr_viz.video). fpr_viz is imported here only: it reads bags with
    this package, so a build dependency on it would be a cycle."""
    try:
        from fpr_viz.video import VideoError, render_bag  # noqa: PLC0415
    except ImportError as exc:
        print(f"fpr_report: no video: fpr_viz is not installed ({exc})", file=sys.stderr)
        return 3
    try:
        res = render_bag(bag, out, robot, fps)
    except (VideoError, RuntimeError, FileNotFoundError) as exc:
        # RuntimeError: MuJoCo found no EGL (tools/bootstrap installs it; docs/visualization.md)
        print(f"fpr_report: no video: {exc}", file=sys.stderr)
        return 3
    print(res.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
