"""MOCAP ingestion core: per-body poses -> one frame per MOCAP exposure -> checked configuration q
with covariance and flags, plus the statistics /diagnostics reports. Also the Qualisys QTM
real-time source (qtm-rt, asyncio). Pure core: no rclpy."""

from __future__ import annotations

import asyncio
import math
import threading
import time
import xml.etree.ElementTree as ET
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fpr_estimator.bodies import BodyPose, ConfigurationSolver, check_pose
from fpr_estimator.sample_filter import SampleGate
from fpr_model import quaternion as quat


@dataclass
class MocapOutput:
    """One measured configuration: stamp [s] (exposure time), q (n_q + 1), covariance (n_q x
    n_q), Configuration flags."""

    stamp_s: float
    q: np.ndarray
    covariance: np.ndarray
    flags: int


class FrameAssembler:
    """Groups per-body poses by stamp. A frame is complete when every body seen within the last
    `expected_window_s` has arrived for its stamp, or `timeout_s` after its first pose (then the
    late bodies are missing). Stamps [s] are the MOCAP exposure times, `now_s` the arrival
    clock."""

    def __init__(self, timeout_s: float = 0.003, expected_window_s: float = 1.0):
        self.timeout_s = timeout_s
        self.window_s = expected_window_s
        self._frames: dict[float, tuple[float, dict[str, BodyPose], set[str]]] = {}
        self._last_seen: dict[str, float] = {}
        self.last_emitted_s = -math.inf
        self.counts: Counter[str] = Counter()
        self._warm = False

    def expected(self, now_s: float) -> set[str]:
        return {b for b, t in self._last_seen.items() if now_s - t <= self.window_s}

    def add(
        self, body: str, stamp_s: float, pose: BodyPose | None, now_s: float
    ) -> list[tuple[float, dict[str, BodyPose]]]:
        """Add one body's pose (None: untracked/invalid at that stamp). Returns the frames that
        became complete, oldest first."""
        self._last_seen[body] = now_s
        if stamp_s <= self.last_emitted_s:
            self.counts["late_pose"] += 1
            return self.poll(now_s)
        first, poses, seen = self._frames.setdefault(stamp_s, (now_s, {}, set()))
        if body in seen:
            self.counts["duplicate_pose"] += 1
        seen.add(body)
        if pose is not None:
            poses[body] = pose
        return self.poll(now_s)

    def poll(self, now_s: float) -> list[tuple[float, dict[str, BodyPose]]]:
        """Frames complete or timed out by now_s (call from a timer too)."""
        out = []
        exp = self.expected(now_s)
        for stamp in sorted(self._frames):
            first, poses, seen = self._frames[stamp]
            # until one frame has timed out, the set of bodies to expect is not known yet
            if (self._warm and exp <= seen) or now_s - first >= self.timeout_s:
                if not exp <= seen:
                    self.counts["frame_timeout"] += 1
                self._warm = True
                out.append((stamp, poses))
        for stamp, _ in out:
            del self._frames[stamp]
        if out:
            newest = out[-1][0]
            # an older stamp still waiting can never be published in order: drop it
            for stamp in [s for s in self._frames if s < newest]:
                del self._frames[stamp]
                self.counts["frame_superseded"] += 1
            self.last_emitted_s = newest
        return out


class MocapCore:
    """Frames of body poses -> checked configurations, with counters by reason and rate /
    latency statistics."""

    #: an arrival this far from its stamp [s] is on another clock (the simulator's stamps while
    #: this node runs on the wall clock, as in the flight graph): no latency, counted instead
    MAX_LATENCY_S = 3600.0

    def __init__(self, solver: ConfigurationSolver, gate: SampleGate | None = None):
        self.solver = solver
        self.gate = gate or SampleGate()
        self.q_last = solver.model.nominal_configuration()
        self.counts: Counter[str] = Counter()
        self.published = 0
        self._stamps: deque[float] = deque(maxlen=400)
        self._latency: deque[float] = deque(maxlen=400)
        self.last_message = ""

    def process(
        self,
        stamp_s: float,
        poses: dict[str, BodyPose],
        arrival_s: float | None = None,
        rejected_bodies: dict[str, str] | None = None,
    ) -> MocapOutput | None:
        """One MOCAP frame (already validated poses; `rejected_bodies` maps a body to why it was
        dropped, for the counters). None when no configuration could be made."""
        for reason in (rejected_bodies or {}).values():
            self.counts[reason] += 1
        res = self.solver.solve(poses, self.q_last)
        if res.missing:
            self.counts["body_missing"] += 1
        if res.q is None:
            self.counts["unsolvable"] += 1
            self.last_message = res.message
            return None
        g = self.gate.check(stamp_s, res.q)
        if not g.accepted:
            self.counts[g.reason] += 1
            return None
        if g.reason:
            self.counts[g.reason] += 1
        self.q_last = res.q
        self.published += 1
        self._stamps.append(stamp_s)
        if arrival_s is not None:
            if abs(arrival_s - stamp_s) <= self.MAX_LATENCY_S:
                self._latency.append(arrival_s - stamp_s)
            else:
                self.counts["stamp_on_other_clock"] += 1
        return MocapOutput(stamp_s, res.q, res.covariance, res.flags | g.flags)

    def rate_hz(self) -> float:
        if len(self._stamps) < 2 or self._stamps[-1] <= self._stamps[0]:
            return 0.0
        return (len(self._stamps) - 1) / (self._stamps[-1] - self._stamps[0])

    def latency_s(self) -> tuple[float, float]:
        """Median and max latency (arrival - stamp) over the recent frames [s]."""
        if not self._latency:
            return math.nan, math.nan
        a = np.array(self._latency)
        return float(np.median(a)), float(np.max(a))


# ----------------------------------------------------------------------------- Qualisys QTM
def qtm_rotation_to_matrix(matrix9: tuple[float, ...]) -> np.ndarray:
    """QTM RT 6D rotation (9 floats) -> 3x3 body-to-world matrix. The RT protocol sends the
    matrix column by column (column-major)."""
    return np.asarray(matrix9, dtype=float).reshape(3, 3).T


def parse_6d_body_names(xml_text: str | bytes) -> list[str]:
    """Names of the 6DOF bodies, in stream order, from QTM's `getparameters 6d` XML."""
    root = ET.fromstring(xml_text)
    names = [e.text or "" for e in root.iterfind(".//The_6D/Body/Name")]
    return [n.strip() for n in names]


def poses_from_6d(
    bodies: list, names: list[str], quat_norm_tol: float = 0.01
) -> tuple[dict[str, BodyPose], dict[str, str]]:
    """qtm_rt's get_6d() body list [(position mm (x, y, z), rotation (matrix,)), ...] -> valid
    poses by name (metres, quaternion x y z w) and, for the others, why ("nan" for untracked
    bodies, which QTM sends as NaN)."""
    poses: dict[str, BodyPose] = {}
    bad: dict[str, str] = {}
    for name, (pos, rot) in zip(names, bodies, strict=False):
        p = np.array([pos[0], pos[1], pos[2]], dtype=float) * 1e-3
        m9 = rot.matrix if hasattr(rot, "matrix") else rot
        r = qtm_rotation_to_matrix(m9)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(r))):
            bad[name] = "nan"
            continue
        if np.max(np.abs(r.T @ r - np.eye(3))) > 2 * quat_norm_tol:
            bad[name] = "non_unit_quaternion"
            continue
        pose, reason = check_pose(p, quat.from_matrix(r), quat_norm_tol)
        if pose is None:
            bad[name] = reason or "nan"
        else:
            poses[name] = pose
    return poses, bad


class QtmClock:
    """QTM frame timestamps [us, QTM's clock] -> local clock [s]: offset = the minimum of
    (arrival - qtm) seen so far (the least-delayed frame), so stamps keep QTM's own spacing."""

    def __init__(self) -> None:
        self.offset_s = math.inf

    def to_local(self, qtm_timestamp_us: int, arrival_s: float) -> float:
        t = qtm_timestamp_us * 1e-6
        self.offset_s = min(self.offset_s, arrival_s - t)
        return t + self.offset_s


@dataclass
class QtmFrame:
    qtm_timestamp_us: int
    frame_number: int
    arrival_s: float
    poses: dict[str, BodyPose]
    rejected: dict[str, str] = field(default_factory=dict)


class QtmSource:
    """Streams 6D frames from QTM (qtm-rt) in a background thread with its own asyncio loop and
    calls `on_frame(QtmFrame)` from that thread. `errors` holds what went wrong (qtm_rt.connect
    returns None on failure instead of raising). `clock` gives the arrival time [s]."""

    def __init__(
        self,
        host: str,
        port: int,
        on_frame: Callable[[QtmFrame], None],
        *,
        version: str = "1.25",
        timeout_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
        quat_norm_tol: float = 0.01,
    ):
        self.host, self.port, self.version, self.timeout_s = host, port, version, timeout_s
        self.on_frame = on_frame
        self.clock = clock
        self.quat_norm_tol = quat_norm_tol
        self.body_names: list[str] = []
        self.errors: list[str] = []
        self.connected = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="qtm_rt", daemon=True)
        self._thread.start()

    def stop(self, join_timeout_s: float = 2.0) -> None:
        loop = self._loop
        if loop is not None and self._stop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._stop.set)
            except RuntimeError:  # the loop closed in between: the thread is ending anyway
                pass
        if self._thread is not None:
            self._thread.join(join_timeout_s)

    def _run(self) -> None:
        self._loop = asyncio.new_event_loop()
        try:
            self._loop.run_until_complete(self._main())
        except Exception as exc:  # report, never kill the node
            self.errors.append(f"qtm source stopped: {exc!r}")
        finally:
            self._loop.close()

    async def _main(self) -> None:
        import qtm_rt

        self._stop = asyncio.Event()
        conn = await qtm_rt.connect(
            self.host, port=self.port, version=self.version, timeout=self.timeout_s
        )
        if conn is None:
            self.errors.append(
                f"cannot connect to QTM at {self.host}:{self.port} (qtm_rt.connect returned None)"
            )
            return
        try:
            xml = await conn.get_parameters(parameters=["6d"])
            self.body_names = parse_6d_body_names(xml)
            if not self.body_names:
                self.errors.append("QTM reports no 6DOF bodies")
            self.connected.set()

            def on_packet(packet) -> None:
                arrival = self.clock()
                got = packet.get_6d()
                if got is None:
                    return
                _, bodies = got
                poses, bad = poses_from_6d(bodies, self.body_names, self.quat_norm_tol)
                self.on_frame(QtmFrame(packet.timestamp, packet.framenumber, arrival, poses, bad))

            await conn.stream_frames(components=["6d"], on_packet=on_packet)
            await self._stop.wait()
            try:
                await asyncio.wait_for(conn.stream_frames_stop(), 1.0)
            except Exception:  # noqa: BLE001 - the link may already be gone at shutdown
                pass
        finally:
            conn.disconnect()
