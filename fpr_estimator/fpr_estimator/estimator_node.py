"""`fpr_estimator`: /fpr/mocap/configuration + /fpr/drone<k>/command -> /fpr/state.

The dynamic-model Kalman filter (kalman.py) predicts with the commanded drone forces
(f_i = thrust_n * body z of the commanded attitude) and fuses each MOCAP configuration at its
stamp. /fpr/state is published at rate_hz, and (publish_on_measurement) right after each
measurement update, so that a lockstep simulation is deterministic. Stamps = the time the
estimate is for.
"""

from __future__ import annotations

import gc
import math
import sys
import time
from array import array
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from fpr_common import qos
from fpr_common.node_main import run_node
from fpr_common.ros import declare_stamp_window, refuse_unknown_parameters, stamp_window_help
from fpr_common.stamp_window import stamp_s as stamp_to_s
from fpr_estimator import params as P
from fpr_estimator import step_profile
from fpr_estimator.filter_config import CONFIG_PARAMETERS
from fpr_estimator.kalman import (
    INPUT_LAG_MODES,
    FilterConfig,
    FprKalmanFilter,
    drone_force_from_command,
    filter_config_from_parameters,
)
from fpr_estimator.mocap_node import s_to_stamp
from fpr_model.description import load_description
from fpr_model.model import FprModel
from fpr_model.stamp_trace import StampTrace
from fpr_msgs.msg import Configuration, DroneCommand, State

_FILTER_DEFAULTS = FilterConfig()

# name: (default, type, description with units, range (numbers) or choices (strings))
PARAMETERS: dict[str, tuple] = {
    "robot": ("3dsr", P.S, "robot description name or path", None),
    "rate_hz": (
        200.0,
        P.F,
        "publish rate [Hz]; 0: only after each measurement (lockstep simulation)",
        (0.0, 2000.0),
    ),
    "publish_on_measurement": (True, P.B, "also publish right after each update", None),
    "model_based": (True, P.B, "dynamic-model prediction", None),
    "accel_density_linear": (
        _FILTER_DEFAULTS.accel_density_linear,
        P.F,
        "white acceleration on the platform velocity [m/s^2/sqrt(Hz)]",
        (0.0, 100.0),
    ),
    "accel_density_angular": (
        _FILTER_DEFAULTS.accel_density_angular,
        P.F,
        "white acceleration on omega_p [rad/s^2/sqrt(Hz)]",
        (0.0, 1000.0),
    ),
    "accel_density_joint": (
        _FILTER_DEFAULTS.accel_density_joint,
        P.F,
        "white acceleration on the joint rates [rad/s^2/sqrt(Hz)]",
        (0.0, 1000.0),
    ),
    "disturbance_density": (
        _FILTER_DEFAULTS.disturbance_density,
        P.F,
        "random walk of the disturbance acceleration, every coordinate alike "
        "[(m|rad)/s^3/sqrt(Hz)]",
        (0.0, 1000.0),
    ),
    "disturbance_force_density": (
        _FILTER_DEFAULTS.disturbance_force_density,
        P.F,
        "random walk of unmodelled forces on the drones, mapped into the disturbance "
        "acceleration by M^-1 J^T [N/s/sqrt(Hz)] (both 0: no disturbance state)",
        (0.0, 1000.0),
    ),
    "force_scale_density": (
        _FILTER_DEFAULTS.force_scale_density,
        P.F,
        "random walk of the force effectiveness kappa (0: off, kappa = 1) [1/s/sqrt(Hz)]",
        (0.0, 10.0),
    ),
    "cv_accel_density_linear": (
        _FILTER_DEFAULTS.cv_accel_density_linear,
        P.F,
        "acceleration noise without force input [m/s^2/sqrt(Hz)]",
        (0.0, 1000.0),
    ),
    "cv_accel_density_angular": (
        _FILTER_DEFAULTS.cv_accel_density_angular,
        P.F,
        "acceleration noise without force input [rad/s^2/sqrt(Hz)]",
        (0.0, 1000.0),
    ),
    "cv_accel_density_joint": (
        _FILTER_DEFAULTS.cv_accel_density_joint,
        P.F,
        "acceleration noise without force input [rad/s^2/sqrt(Hz)]",
        (0.0, 1000.0),
    ),
    "sigma_position_m": (
        _FILTER_DEFAULTS.sigma_position_m,
        P.F,
        "measurement sigma when the configuration has no covariance [m]",
        (1e-6, 1.0),
    ),
    "sigma_rotation_deg": (
        math.degrees(_FILTER_DEFAULTS.sigma_rotation_rad),
        P.F,
        "idem [deg]",
        (1e-4, 30.0),
    ),
    "sigma_joint_deg": (
        math.degrees(_FILTER_DEFAULTS.sigma_joint_rad),
        P.F,
        "idem [deg]",
        (1e-4, 30.0),
    ),
    "max_dt_s": (_FILTER_DEFAULTS.max_dt_s, P.F, "sub-step [s]", (1e-4, 0.1)),
    "history_s": (_FILTER_DEFAULTS.history_s, P.F, "kept for late measurements [s]", (0.01, 5.0)),
    "input_timeout_s": (
        _FILTER_DEFAULTS.input_timeout_s,
        P.F,
        "forces older than this are not used [s]",
        (1e-3, 10.0),
    ),
    "input_lag_s": (
        _FILTER_DEFAULTS.input_lag_s,
        P.F,
        "first-order lag of the drones' applied force behind the command [s] "
        "(~1 / MC_ROLL_P; 0: as commanded)",
        (0.0, 5.0),
    ),
    "input_lag_mode": (
        _FILTER_DEFAULTS.input_lag_mode,
        P.S,
        "what input_lag_s lags: vector (the whole force) | direction (the thrust magnitude at "
        "once, its direction lagged: the drone's attitude loop)",
        INPUT_LAG_MODES,
    ),
    "thrust_lag_s": (
        _FILTER_DEFAULTS.thrust_lag_s,
        P.F,
        "input_lag_mode direction: first-order lag of the thrust magnitude (motors) [s] "
        "(0: at once)",
        (0.0, 5.0),
    ),
    "gate_probability": (
        _FILTER_DEFAULTS.gate_probability,
        P.F,
        "Mahalanobis gate (chi-square probability)",
        (0.6, 0.9999999),
    ),
    "gate_max_consecutive": (
        _FILTER_DEFAULTS.gate_max_consecutive,
        P.I,
        "re-initialise after this many consecutive rejections",
        (1, 100000),
    ),
    "stale_after_s": (
        _FILTER_DEFAULTS.stale_after_s,
        P.F,
        "flag the state stale after this long without measurement [s]",
        (1e-3, 10.0),
    ),
    "transition": ("kinematic", P.S, "kinematic | numerical", ("kinematic", "numerical")),
    "joint_overrides": (
        "",
        P.S,
        "joint noise by joint name, e.g. 'leg1_u_a: accel_density=0.1 sigma_deg=0.5'",
        None,
    ),
    "diagnostics_period_s": (1.0, P.F, "/diagnostics period [s]", (0.05, 60.0)),
    "trace_file": (
        "",
        P.S,
        "write a wall-clock trace of the state publications (fpr_model.stamp_trace) to this "
        "JSON file at exit; empty = off",
        None,
    ),
}


#: the parameters that make up the filter's configuration (filter_config_from_parameters)
FILTER_PARAMETERS = tuple(k for k in PARAMETERS if k in CONFIG_PARAMETERS)


class EstimatorNode(Node):
    def __init__(self, **kwargs):
        super().__init__("fpr_estimator", **kwargs)
        v = P.declare_table(self, PARAMETERS)
        robot = v["robot"]
        self.rate_hz = v["rate_hz"]
        self.publish_on_measurement = v["publish_on_measurement"]
        cfg = filter_config_from_parameters({k: v[k] for k in FILTER_PARAMETERS})
        self.diag_period = v["diagnostics_period_s"]
        try:
            self.stamp_window = declare_stamp_window(self)
        except ValueError as exc:
            raise P.ParameterError(str(exc)) from exc
        trace_file = v["trace_file"]
        self._trace = StampTrace(self.get_name(), trace_file) if trace_file else None
        try:
            cfg.validate()
        except ValueError as exc:
            raise P.ParameterError(f"parameter {exc}") from exc
        self.model = FprModel(load_description(robot))
        try:
            self.kf = FprKalmanFilter(self.model, cfg)
        except ValueError as exc:  # joint_overrides names a joint or key the robot lacks
            raise P.ParameterError(f"parameter {exc}") from exc
        # FPR_ESTIMATOR_PROFILE=file.json: each step's sections timed (fpr_estimator.step_profile)
        self._profile = step_profile.from_environment()
        if self._profile is not None:
            self._profile.attach(self.kf)
        n = self.model.n
        # the drones' force vector f (3n, world, N) from their latest valid commands
        self._forces = np.zeros(3 * n)
        self._heard = [False] * n
        self.state_pub = self.create_publisher(State, "/fpr/state", qos.STATE_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS_QOS)
        self.create_subscription(
            Configuration, "/fpr/mocap/configuration", self._on_configuration, qos.SENSOR_QOS
        )
        # each drone's command stream keeps its own reference ("tracked"; "clock" has none)
        self._command_windows = [self.stamp_window.like() for _ in range(n)]
        for k in range(n):
            self.create_subscription(
                DroneCommand,
                f"/fpr/drone{k + 1}/command",
                lambda msg, k=k: self._on_command(k, msg),
                # a queue: a stranger's command cannot displace the controller's; each is
                # judged in order, the newest accepted is the drone's force
                qos.COMMAND_READER_QOS,
            )
        self._last_update_wall = math.nan
        self._latency_s = math.nan
        # filter time per measurement [s] (update + the prediction to the published time), the
        # last 1000, wall and thread CPU time (without the time the scheduler gave other
        # processes): /diagnostics filter_step_us_* (issue 5's step time, in the node)
        self._step_s: deque[float] = deque(maxlen=1000)
        self._step_cpu_s: deque[float] = deque(maxlen=1000)
        if self.rate_hz > 0.0:
            self.create_timer(1.0 / self.rate_hz, self._on_timer)
        self.create_timer(self.diag_period, self._publish_diagnostics)
        try:  # a misspelt parameter would run on its default: refused
            refuse_unknown_parameters(self)
        except ValueError as exc:
            raise P.ParameterError(str(exc)) from exc
        # what exists now lives as long as the node: out of the cyclic GC's scans, whose full
        # collection of it took ~60 ms inside a step in flight (fpr_estimator.step_profile)
        gc.freeze()

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # --------------------------------------------------------------------------- inputs
    def _on_command(self, k: int, msg: DroneCommand) -> None:
        w = self._command_windows[k]
        if w.check(stamp_to_s(msg.header.stamp), self._now_s()):
            self.stamp_window.counts.update({w.last_rejection.split(":")[0]: 1})
            self.stamp_window.last_rejection = f"drone{k + 1} command: {w.last_rejection}"
            return  # counted (count_stamp_*): a foreign force never enters the filter
        a = msg.attitude
        thrust = msg.thrust_n
        if not math.isfinite(thrust):
            self.kf.stats.counts["bad_input"] += 1
            return
        try:
            fk = drone_force_from_command(thrust, (a.x, a.y, a.z, a.w))
        except ValueError:
            self.kf.stats.counts["bad_input"] += 1
            return
        # only drone k's block changes; the vector is complete once every drone has spoken
        self._forces[3 * k : 3 * k + 3] = fk
        self._heard[k] = True
        if all(self._heard):
            # the force acts from when the command is received (the command's stamp is the
            # state it was computed from, earlier)
            self.kf.set_input(self._now_s(), self._forces.copy())

    def _on_configuration(self, msg: Configuration) -> None:
        n_q = self.model.n_q
        p, o = msg.platform.position, msg.platform.orientation
        joints = msg.joint_positions
        if len(joints) != n_q - 6:
            self.kf.stats.counts["bad_size"] += 1
            return
        q = np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w, *joints])
        if q.shape != (n_q + 1,):
            self.kf.stats.counts["bad_size"] += 1
            return
        R = None
        if len(msg.covariance) == n_q * n_q:
            R = np.asarray(msg.covariance, dtype=float).reshape(n_q, n_q)
        t_m = stamp_to_s(msg.header.stamp)
        now = self._now_s()
        if self.stamp_window.check(t_m, now):
            # counted (count_stamp_*); no answer: one would carry the bad stamp downstream
            return
        if now <= 0.0:
            # use_sim_time and no /clock yet (a simulator starts before its first tick reaches
            # us): there is no time to compare with, so the stamp stands in. Without this every
            # measurement looked 1 s ahead of "now" and re-initialised the filter (a flight's
            # start logged ~400 "clock jumped back")
            now = t_m
        else:
            self._latency_s = now - t_m
        if self.kf.initialized and now < self.kf.t - 1.0:
            # the clock went back (simulation restarted): start again
            self.get_logger().warn("clock jumped back: re-initialising the filter")
            self.kf = FprKalmanFilter(self.model, self.kf.cfg)
            if self._profile is not None:
                self._profile.attach(self.kf)
        if self._profile is not None:
            self._profile.begin()
        c0, t0 = time.thread_time(), time.perf_counter()
        res = self.kf.update(t_m, q, R)
        step_s, step_cpu_s = time.perf_counter() - t0, time.thread_time() - c0
        # without the timer (rate_hz 0, lockstep simulation) every measurement gets an answer,
        # a rejected one too (the prediction), or the loop would wait for a state forever
        if (
            self.publish_on_measurement
            and self.kf.initialized
            and (res.accepted or self.rate_hz == 0.0)
        ):
            wall_s, cpu_s = self._publish(max(now, self.kf.t), answers_s=t_m)
            step_s, step_cpu_s = step_s + wall_s, step_cpu_s + cpu_s
        self._step_s.append(step_s)
        self._step_cpu_s.append(step_cpu_s)
        if self._profile is not None:
            self._profile.end(step_s, step_cpu_s)

    def _on_timer(self) -> None:
        if self.kf.initialized:
            self._publish(self._now_s())

    # --------------------------------------------------------------------------- output
    def _publish(self, t: float, answers_s: float | None = None) -> tuple[float, float]:
        """Publish the estimate at t (answering the measurement stamped answers_s, if one);
        returns the filter's wall and CPU time for it [s]."""
        kf = self.kf
        c0, t0 = time.thread_time(), time.perf_counter()
        kf.predict_to(max(t, kf.t))
        e = kf.estimate()
        filter_s = (time.perf_counter() - t0, time.thread_time() - c0)
        m = State()
        m.header.stamp = s_to_stamp(e.t_s)
        m.header.frame_id = "world"
        # float64[] fields take an array.array('d') as is; a list gets a per-element type and
        # range check in the generated setter (324 covariance entries on every 5 ms state)
        q, v = e.q.tolist(), e.v.tolist()
        p = m.platform.position
        p.x, p.y, p.z = q[0:3]
        o = m.platform.orientation
        o.x, o.y, o.z, o.w = q[3:7]
        m.joint_positions = array("d", q[7:])
        lin, ang = m.platform_velocity.linear, m.platform_velocity.angular
        lin.x, lin.y, lin.z = v[0:3]
        ang.x, ang.y, ang.z = v[3:6]
        m.joint_velocities = array("d", v[6:])
        cov = array("d")
        cov.frombytes(np.ascontiguousarray(e.covariance, dtype=np.float64).tobytes())
        m.covariance = cov
        m.disturbance_acceleration = array("d", e.disturbance.tolist())
        m.measurement_age_s = float(e.measurement_age_s)
        m.stale = bool(e.stale)
        self.state_pub.publish(m)
        if self._trace is not None:
            self._trace.record(e.t_s, answers_s)
        return filter_s

    def _publish_diagnostics(self) -> None:
        kf = self.kf
        st = DiagnosticStatus(name="fpr_estimator", hardware_id=self.model.description.name)
        e = kf.estimate()
        if not kf.initialized and kf.stats.counts["diverged"]:
            st.level, st.message = (
                DiagnosticStatus.ERROR,
                "prediction diverged (count_diverged): re-initialising at the next measurement",
            )
        elif not kf.initialized:
            st.level, st.message = DiagnosticStatus.WARN, "no measurement yet"
        elif e.stale:
            st.level, st.message = DiagnosticStatus.ERROR, "stale: no recent MOCAP measurement"
        elif not e.input_fresh and kf.cfg.model_based:
            st.level, st.message = DiagnosticStatus.WARN, "no drone commands: constant velocity"
        else:
            st.level, st.message = DiagnosticStatus.OK, "ok"
        bad_stamps = self.stamp_window.new_rejections()
        if bad_stamps and st.level == DiagnosticStatus.OK:
            st.level = DiagnosticStatus.WARN
            st.message = f"{bad_stamps} inputs rejected on their stamp: " + (
                self.stamp_window.last_rejection
            )
        s = kf.stats
        kv = {
            "accepted": str(s.accepted),
            "measurement_age_s": f"{e.measurement_age_s:.4f}",
            "measurement_latency_ms": f"{self._latency_s * 1e3:.2f}",
            "nis_last": f"{s.last_nis:.2f}",
            "nis_mean": f"{s.nis_mean:.2f}",
            "nis_expected": str(self.model.n_q),
            "gate_d2": f"{kf.gate_d2:.2f}",
            "prediction_steps": str(s.prediction_steps),
            "rewinds": str(s.rewinds),
        }
        if kf.with_k:
            kv["force_scale"] = f"{e.force_scale:.4f}"
            kv["force_scale_sigma"] = f"{e.force_scale_sigma:.4f}"
        if s.innovation_rms is not None:
            kv["innovation_rms_position_mm"] = f"{np.linalg.norm(s.innovation_rms[0:3]) * 1e3:.3f}"
            kv["innovation_rms_rotation_deg"] = (
                f"{math.degrees(np.linalg.norm(s.innovation_rms[3:6])):.3f}"
            )
        if self._step_s:
            for key, samples in (
                ("filter_step_us", self._step_s),
                ("filter_step_cpu_us", self._step_cpu_s),
            ):
                us = np.array(samples) * 1e6
                kv[f"{key}_median"] = f"{np.median(us):.1f}"
                kv[f"{key}_p99"] = f"{np.percentile(us, 99):.1f}"
        kv.update({f"count_{k}": str(v) for k, v in sorted(s.counts.items())})
        kv.update(self.stamp_window.diagnostics())
        st.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
        arr = DiagnosticArray()
        # /diagnostics has one time base, the wall clock, whatever use_sim_time says
        arr.header.stamp = Clock(clock_type=ClockType.SYSTEM_TIME).now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)

    def close(self) -> None:
        """What the process does before destroying the node (its main, or fpr_container)."""
        if self._trace is not None:
            self._trace.write()
        if self._profile is not None:
            self._profile.write()


def create_node(**node_kwargs) -> EstimatorNode:
    """For fpr_container (fpr_bringup.container): the node, built with its own arguments."""
    return EstimatorNode(**node_kwargs)


def main(args: list[str] | None = None) -> int:
    rows = P.help_params(PARAMETERS) + stamp_window_help()
    return run_node(
        "fpr_estimator", EstimatorNode, args, __doc__, rows, refused=(P.ParameterError,)
    )


if __name__ == "__main__":
    sys.exit(main())
