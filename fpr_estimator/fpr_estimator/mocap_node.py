"""`fpr_mocap`: MOCAP rigid bodies -> /fpr/mocap/configuration (fpr_msgs/Configuration).

Sources (parameter `source`, fpr_estimator.mocap_sources, one module each): "pose_topics" -
geometry_msgs/PoseStamped on /mocap/<body>/pose per body (standard ROS 2 MOCAP drivers, fpr_sim),
grouped into one frame per stamp; "frame_topic" - one fpr_msgs/MocapFrame per frame on
`frame_topic` (fpr_sim's mocap_output: frame); "qtm" - Qualisys QTM over its real-time protocol
(qtm-rt) with QTM's frame timestamps. Thin node: the work is in mocap_core / bodies /
sample_filter.
"""

from __future__ import annotations

import math
import sys
import threading
from array import array

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.time import Time

from fpr_common import qos
from fpr_common.node_main import run_node
from fpr_common.ros import declare_stamp_window, refuse_unknown_parameters, stamp_window_help
from fpr_estimator import params as P
from fpr_estimator.bodies import BodyMap, ConfigurationSolver
from fpr_estimator.mocap_core import MocapCore, MocapOutput
from fpr_estimator.mocap_sources import SOURCES, MocapSource
from fpr_estimator.mocap_sources.qtm import QtmSource
from fpr_estimator.sample_filter import SampleGate
from fpr_model.description import load_description
from fpr_model.model import FprModel
from fpr_model.stamp_trace import StampTrace
from fpr_msgs.msg import Configuration


def s_to_stamp(t: float):
    return Time(nanoseconds=round(t * 1e9)).to_msg()


# name: (default, type, description with units, range (numbers) or choices (strings))
PARAMETERS: dict[str, tuple] = {
    "robot": ("3dsr", P.S, "robot description name or path", None),
    "source": ("pose_topics", P.S, "where the frames come from (mocap_sources)", tuple(SOURCES)),
    "body_names": (
        [],
        P.SA,
        "robot part -> MOCAP body name overrides, 'part=body' (empty body: not tracked)",
        None,
    ),
    "topic_format": ("/mocap/{body}/pose", P.S, "PoseStamped topic per body", None),
    "frame_topic": ("/mocap/frame", P.S, "MocapFrame topic (source: frame_topic)", None),
    "frame_timeout_s": (0.003, P.F, "wait for a frame's late bodies [s]", (1e-4, 0.1)),
    "sigma_position_m": (1e-3, P.F, "MOCAP position sigma [m]", (1e-6, 0.1)),
    "sigma_rotation_deg": (0.5, P.F, "MOCAP rotation sigma [deg]", (1e-4, 10.0)),
    "fit_platform_and_drones": (
        True,
        P.B,
        "fit q to the platform's pose and every drone's position (weighted least squares); "
        "false: the platform from its body alone, each leg from its own bodies",
        None,
    ),
    "fit_max_rms_sigma": (
        2.5,
        P.F,
        "refuse the fit (keep the direct solution) above this residual rms per redundant "
        "degree, sqrt(chi^2 / (m - n_q)) [sigma]",
        (0.5, 1e3),
    ),
    "quat_norm_tol": (0.01, P.F, "accepted |norm(quaternion) - 1|", (1e-6, 0.5)),
    "jump_m": (0.05, P.F, "jump flag: distance [m]", (0.0, 10.0)),
    "max_speed_m_s": (10.0, P.F, "jump flag: plausible speed [m/s]", (0.0, 100.0)),
    "jump_deg": (10.0, P.F, "jump flag: angle [deg]", (0.0, 180.0)),
    "max_rate_deg_s": (1150.0, P.F, "jump flag: plausible rate [deg/s]", (0.0, 1e5)),
    "publish_unsolved": (
        False,
        P.B,
        "for a frame that gives no configuration, publish one with all of q NaN and "
        "FLAG_UNSOLVED (the lockstep simulation waits for an answer to every frame)",
        None,
    ),
    "diagnostics_period_s": (1.0, P.F, "/diagnostics period [s]", (0.05, 60.0)),
    "trace_file": (
        "",
        P.S,
        "write a wall-clock trace of the configuration publications (fpr_model.stamp_trace) "
        "to this JSON file at exit; empty = off",
        None,
    ),
    "qtm_host": ("127.0.0.1", P.S, "QTM computer", None),
    "qtm_port": (22223, P.I, "QTM RT port (LE)", (1, 65535)),
    "qtm_version": ("1.25", P.S, "QTM RT protocol version", None),
}


class MocapNode(Node):
    def __init__(self, **kwargs):
        super().__init__("fpr_mocap", **kwargs)
        v = P.declare_table(self, PARAMETERS)
        robot = v["robot"]
        self.source = v["source"]
        mapping = P.parse_mapping(
            "body_names",
            v["body_names"],
        )
        self.topic_format = v["topic_format"]
        self.frame_topic = v["frame_topic"]
        try:
            self.stamp_window = declare_stamp_window(self)
        except ValueError as exc:
            raise P.ParameterError(str(exc)) from exc
        self.frame_timeout_s = v["frame_timeout_s"]
        sp = v["sigma_position_m"]
        sr = v["sigma_rotation_deg"]
        fit = v["fit_platform_and_drones"]
        fit_rms = v["fit_max_rms_sigma"]
        gate = SampleGate(
            quat_norm_tol=v["quat_norm_tol"],
            jump_m=v["jump_m"],
            max_speed_m_s=v["max_speed_m_s"],
            jump_rad=math.radians(v["jump_deg"]),
            max_rate_rad_s=math.radians(v["max_rate_deg_s"]),
        )
        self.publish_unsolved = v["publish_unsolved"]
        self.diag_period = v["diagnostics_period_s"]
        trace_file = v["trace_file"]
        self._trace = StampTrace(self.get_name(), trace_file) if trace_file else None
        self.qtm_host = v["qtm_host"]
        self.qtm_port = v["qtm_port"]
        self.qtm_version = v["qtm_version"]

        desc = load_description(robot)
        self.model = FprModel(desc)
        try:
            body_map = BodyMap.from_description(desc, mapping)
        except ValueError as exc:
            raise P.ParameterError(str(exc)) from exc
        solver = ConfigurationSolver(
            self.model,
            body_map,
            sigma_position_m=sp,
            sigma_rotation_rad=math.radians(sr),
            fit_platform_and_drones=fit,
            fit_max_rms_sigma=fit_rms,
        )
        self.core = MocapCore(solver, gate)
        self.quat_tol = gate.quat_norm_tol
        self.joint_names = list(desc.joint_names)
        self.lock = threading.Lock()
        self.pub = self.create_publisher(Configuration, "/fpr/mocap/configuration", qos.SENSOR_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS_QOS)
        self.src: MocapSource = SOURCES[self.source](self, body_map.all_bodies())
        self._diag_timer = self.create_timer(self.diag_period, self._publish_diagnostics)
        try:  # a misspelt parameter would run on its default: refused
            refuse_unknown_parameters(self)
        except ValueError as exc:
            raise P.ParameterError(str(exc)) from exc

    @property
    def qtm(self) -> QtmSource | None:
        """The QTM client, with source `qtm`."""
        return getattr(self.src, "client", None)

    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # --------------------------------------------------------- what the sources hand over
    def take_frame(self, stamp_s: float, poses, arrival_s: float, rejected=None) -> None:
        """One whole frame of body poses (exposure stamp [s], arrival [s] on this node's
        clock): the stamp window, then the core, then the answer."""
        with self.lock:
            if self.stamp_window.check(stamp_s, arrival_s):
                # counted; no answer either (publish_unsolved would carry the bad stamp on)
                return
            self._publish_result(stamp_s, self.core.process(stamp_s, poses, arrival_s, rejected))

    def emit(self, frames, now: float) -> None:
        """Frames a source grouped itself (stamps checked per pose); call with the lock."""
        for stamp, poses in frames:
            self._publish_result(stamp, self.core.process(stamp, poses, arrival_s=now))

    # ---------------------------------------------------------------------------- publish
    def _publish_result(self, stamp_s: float, out: MocapOutput | None) -> None:
        if out is not None:
            self._publish(out)
        elif self.publish_unsolved:
            m = Configuration()
            m.header.stamp = s_to_stamp(stamp_s)
            m.header.frame_id = "world"
            nan = math.nan
            m.platform.position.x = m.platform.position.y = m.platform.position.z = nan
            o = m.platform.orientation
            o.x = o.y = o.z = o.w = nan
            m.joint_positions = [nan] * len(self.joint_names)
            m.joint_names = self.joint_names
            m.flags = Configuration.FLAG_UNSOLVED | Configuration.FLAG_BODY_MISSING
            self.core.counts["unsolved_published"] += 1
            self.pub.publish(m)
            if self._trace is not None:
                self._trace.record(stamp_s)

    def _publish(self, out: MocapOutput) -> None:
        m = Configuration()
        m.header.stamp = s_to_stamp(out.stamp_s)
        m.header.frame_id = "world"
        q = out.q
        m.platform.position.x, m.platform.position.y, m.platform.position.z = (
            float(x) for x in q[0:3]
        )
        o = m.platform.orientation
        o.x, o.y, o.z, o.w = (float(x) for x in q[3:7])
        # float64[] fields take an array.array('d') as is (a list is checked element by element)
        m.joint_positions = array("d", q[7:].tolist())
        m.joint_names = self.joint_names
        m.covariance = array("d", out.covariance.reshape(-1).tolist())
        m.flags = int(out.flags)
        self.pub.publish(m)
        if self._trace is not None:
            self._trace.record(out.stamp_s)

    def _publish_diagnostics(self) -> None:
        with self.lock:
            rate = self.core.rate_hz()
            lat_med, lat_max = self.core.latency_s()
            counts = dict(self.core.counts)
            counts.update(self.src.counts())
            published = self.core.published
            msg_txt = self.core.last_message
            new_bad_stamps = self.stamp_window.new_rejections()
            stamp_kv = self.stamp_window.diagnostics()
        st = DiagnosticStatus(name="fpr_mocap", hardware_id=self.source)
        level, text = DiagnosticStatus.OK, "ok"
        if (err := self.src.error()) is not None:
            level, text = DiagnosticStatus.ERROR, err
        elif new_bad_stamps:
            why = self.stamp_window.last_rejection
            level, text = DiagnosticStatus.WARN, f"{new_bad_stamps} frames rejected: {why}"
        elif published == 0:
            level, text = DiagnosticStatus.WARN, msg_txt or "no MOCAP frame yet"
        elif counts.get("unsolvable", 0) or counts.get("body_missing", 0):
            level, text = DiagnosticStatus.WARN, msg_txt or "bodies missing"
        st.level, st.message = level, text
        kv = {
            "rate_hz": f"{rate:.1f}",
            "latency_median_ms": f"{lat_med * 1e3:.2f}",
            "latency_max_ms": f"{lat_max * 1e3:.2f}",
            "published": str(published),
        }
        kv.update({f"count_{k}": str(v) for k, v in sorted(counts.items())})
        kv.update(stamp_kv)
        st.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)

    def close(self) -> None:
        """What the process does before destroying the node (its main, or fpr_container)."""
        if self._trace is not None:
            self._trace.write()

    def destroy_node(self):
        if hasattr(self, "src"):  # not when the constructor failed before the source
            self.src.stop()
        return super().destroy_node()


def create_node(**node_kwargs) -> MocapNode:
    """For fpr_container (fpr_bringup.container): the node, built with its own arguments."""
    return MocapNode(**node_kwargs)


def main(args: list[str] | None = None) -> int:
    rows = P.help_params(PARAMETERS) + stamp_window_help()
    return run_node("fpr_mocap", MocapNode, args, __doc__, rows, refused=(P.ParameterError,))


if __name__ == "__main__":
    sys.exit(main())
