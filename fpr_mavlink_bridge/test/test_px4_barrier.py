"""The set-point barrier (px4_barrier): pure rules, and the relay core against the fake PX4,
which answers a TIMESYNC request in order from its receive thread as PX4's MavlinkReceiver does."""

from __future__ import annotations

import os
import time

os.environ["MAVLINK20"] = "1"
from fpr_mavlink_bridge.fake_px4 import FakePx4  # noqa: E402
from fpr_mavlink_bridge.px4_barrier import SetpointBarrier  # noqa: E402
from fpr_mavlink_bridge.relay_core import LINK_OK  # noqa: E402
from fpr_mavlink_bridge.test.test_relay_core import CMD, drive, make_core  # noqa: E402


# --- pure rules ---------------------------------------------------------------------------------
def test_an_echo_reports_its_stamp_and_every_earlier_markers():
    b = SetpointBarrier()
    m1, m2, m3 = b.marker(10), b.marker(20), b.marker(15)
    assert m1 < 0 and m2 < 0 and len({m1, m2, m3}) == 3
    assert all(b.is_marker(m) for m in (m1, m2, m3)) and not b.is_marker(1_000)
    assert b.on_echo(m2) == 20  # PX4 reads in order: marker 1 was handled before marker 2
    assert b.pending == 1
    assert b.on_echo(m1) is None  # already covered
    assert b.on_echo(m3) == 15 and b.pending == 0
    assert b.reported_ns == 20 and b.echoes == 2 and b.markers_sent == 3


def test_a_command_that_sent_nothing_is_reported_at_once_or_with_the_marker_in_flight():
    b = SetpointBarrier()
    assert b.unsent(5) == 5  # nothing in flight: nothing for PX4 to take
    m = b.marker(10)
    assert b.unsent(12) is None  # reported with the marker, never before PX4 holds 10
    assert b.on_echo(m) == 12


def test_unanswered_markers_are_bounded():
    b = SetpointBarrier(max_pending=3)
    for s in range(5):
        b.marker(s)
    assert b.pending == 3 and b.dropped == 2


# --- against the fake PX4 -------------------------------------------------------------------
def test_the_marker_follows_its_setpoint_and_its_echo_reports_the_command_stamp():
    with FakePx4() as fake:
        core = make_core(f"udpout:{fake.address}")
        core.barrier = SetpointBarrier()
        assert drive(core, 3.0, until=lambda: core.status(time.monotonic()).link == LINK_OK)
        drive(core, 1.2)  # the relay's own TIMESYNC has answered (2 Hz until synced)
        assert core.timesync.synced
        rejected = core.timesync.rejected
        reports = []
        for k in range(5):
            stamp_ns = 2_000_000_000 + 5_000_000 * k
            sent = core.setpoints_sent
            core.on_command(CMD, time.monotonic())
            assert core.setpoints_sent == sent + 1
            core.send_barrier_marker(stamp_ns)
            deadline = time.monotonic() + 10.0  # loaded machine: generous, polled
            while core.barrier.pending and time.monotonic() < deadline:
                if core.link.wait_readable(0.1):
                    core.receive(time.monotonic())
            reports += core.drain_barrier_reports()
        received = [r.msg for r in fake.messages()]
        core.close()
    assert reports == [2_000_000_000 + 5_000_000 * k for k in range(5)]
    # on the wire: each marker (TIMESYNC tc1 = 0, ts1 < 0) right after a SET_ATTITUDE_TARGET
    kinds = [
        ("marker" if m.get_type() == "TIMESYNC" and m.ts1 < 0 else m.get_type())
        for m in received
        if m.get_type() in ("SET_ATTITUDE_TARGET", "TIMESYNC")
    ]
    markers = [i for i, k in enumerate(kinds) if k == "marker"]
    assert len(markers) == 5
    assert all(kinds[i - 1] == "SET_ATTITUDE_TARGET" for i in markers), kinds
    # the relay's own offset estimate never took an echo for an answer
    assert core.timesync.rejected == rejected
