"""MOCAP source `qtm`: Qualisys QTM over its real-time protocol (qtm-rt, asyncio, in a thread of
its own), stamped with QTM's frame timestamps on the local clock (QtmClock). The protocol
client (QtmSource) and its parsing are pure: no rclpy."""

from __future__ import annotations

import asyncio
import math
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fpr_estimator.bodies import BodyPose, check_pose
from fpr_model import quaternion as quat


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


class Qtm:
    """The QTM client as the node's source (fpr_estimator.mocap_sources.MocapSource): frames
    from its thread, stamped on the local clock."""

    name = "qtm"

    def __init__(self, node, bodies: list[str]):
        self.node = node
        self.clock = QtmClock()
        self.client = QtmSource(
            node.qtm_host,
            node.qtm_port,
            self._on_frame,
            version=node.qtm_version,
            clock=node.now_s,
            quat_norm_tol=node.quat_tol,
        )
        self.client.start()

    def _on_frame(self, frame: QtmFrame) -> None:  # from the qtm_rt thread
        stamp = self.clock.to_local(frame.qtm_timestamp_us, frame.arrival_s)  # this thread's only
        self.node.take_frame(stamp, frame.poses, frame.arrival_s, frame.rejected)

    def counts(self) -> dict[str, int]:
        return {}

    def error(self) -> str | None:
        return self.client.errors[-1] if self.client.errors else None

    def stop(self) -> None:
        self.client.stop()
