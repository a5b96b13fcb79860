"""The set-point barrier (no rclpy): knowing when PX4 has taken a set-point the relay sent.

PX4's MAVLink receive thread (src/modules/mavlink/mavlink_receiver.cpp, MavlinkReceiver::run)
reads a link's datagrams in order and hands each message, in order, first to its own handlers
(SET_ATTITUDE_TARGET: offboard_control_mode and, in OFFBOARD, vehicle_attitude_setpoint
published to uORB; ODOMETRY: vehicle_visual_odometry) and then to MavlinkTimesync, which
answers a TIMESYNC request (tc1 = 0) at once from that thread with tc1 = its time [ns] and ts1
echoed (mavlink_timesync.cpp). A request sent after a set-point is therefore answered only once
PX4 has published that set-point, and everything sent before it.

The relay marks each set-point it forwards with such a request, ts1 = -(marker number), and on
the echo reports the newest command stamp PX4 now holds. Negative ts1 never collides with the
relay's own TIMESYNC requests (ts1 = its clock, > 0), and PX4 only estimates its offset from
answers to *its* requests (tc1 > 0), so the markers leave both offset estimates alone.
In lockstep (fpr_sim's px4_sitl backend) the simulator steps PX4 on once every drone's report
has come: each set-point then acts from the same HIL step on every run.
"""

from __future__ import annotations

from collections import deque


class SetpointBarrier:
    """Markers in flight and the command stamps [ns] they vouch for (single-threaded)."""

    def __init__(self, max_pending: int = 1000) -> None:
        #: (marker number, newest command stamp [ns] judged up to that marker), oldest first
        self._pending: deque[list] = deque()
        self._next = 1
        self.max_pending = max_pending
        self.markers_sent = 0
        self.echoes = 0
        #: markers given up because too many were unanswered (PX4 silent)
        self.dropped = 0
        #: the newest stamp reported [ns]
        self.reported_ns = -1

    @staticmethod
    def is_marker(ts1: int) -> bool:
        """A TIMESYNC ts1 of ours (a marker), not a clock stamp."""
        return ts1 < 0

    @property
    def pending(self) -> int:
        return len(self._pending)

    def marker(self, stamp_ns: int) -> int:
        """The ts1 of a marker to send right after the set-point stamped `stamp_ns` [ns]."""
        n = self._next
        self._next += 1
        self._pending.append([n, stamp_ns])
        if len(self._pending) > self.max_pending:
            self._pending.popleft()
            self.dropped += 1
        self.markers_sent += 1
        return -n

    def unsent(self, stamp_ns: int) -> int | None:
        """A command stamped `stamp_ns` [ns] sent PX4 nothing (not streaming, refused): the stamp
        to report now, or None when a marker is still in flight (it carries the stamp)."""
        if self._pending:
            self._pending[-1][1] = max(self._pending[-1][1], stamp_ns)
            return None
        return self._report(stamp_ns)

    def on_echo(self, ts1: int) -> int | None:
        """PX4 answered marker -ts1 (so every earlier one too: it reads in order). The stamp to
        report [ns], or None (an unknown or already reported marker)."""
        n = -int(ts1)
        newest = None
        while self._pending and self._pending[0][0] <= n:
            _, s = self._pending.popleft()
            newest = s if newest is None else max(newest, s)
        if newest is None:
            return None
        self.echoes += 1
        return self._report(newest)

    def _report(self, stamp_ns: int) -> int:
        self.reported_ns = max(self.reported_ns, stamp_ns)
        return stamp_ns
