"""Parity with the real PX4's vision fusion test (test_px4_sitl): the fake PX4 answers TIMESYNC,
takes the relay's ODOMETRY as external vision, and only that removes its heading error."""

from __future__ import annotations

import math
import os
import time

os.environ["MAVLINK20"] = "1"
from fpr_mavlink_bridge import frames  # noqa: E402
from fpr_mavlink_bridge.fake_px4 import FakePx4  # noqa: E402
from fpr_mavlink_bridge.relay_core import MavlinkLink, RelayConfig, RelayCore  # noqa: E402
from fpr_mavlink_bridge.thrust_curve import ThrustCurve  # noqa: E402

CURVE = ThrustCurve(hover_thrust_n=10.297, hover_thrust_normalized=0.5961, mdl_fac=0.1)
#: the true attitude (NED/FRD, w x y z): heading 30 deg, level
YAW_TRUE_RAD = math.radians(30.0)
Q_TRUE_NED = (math.cos(YAW_TRUE_RAD / 2), 0.0, 0.0, math.sin(YAW_TRUE_RAD / 2))
P_TRUE_ENU = (0.40, -0.25, 0.0)


def _yaw_err_deg(core: RelayCore) -> float:
    q = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(core.status(time.monotonic()).q_enu_flu_xyzw)
    w, x, y, z = q
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return abs(math.degrees(math.atan2(math.sin(yaw - YAW_TRUE_RAD), math.cos(yaw - YAW_TRUE_RAD))))


def _run(vision: bool, duration_s: float):
    """The real-PX4 test's loop: the true pose fed at 50 Hz (or not) while the fake PX4's
    estimate starts 25 deg off; returns (start error, last yaw error [deg], last position error
    [m], time [s] from the first vision pose to 2 s of yaw < 1 deg and position < 2 cm or None,
    ODOMETRY the fake took)."""
    with FakePx4(initial_heading_error_deg=25.0) as fake:
        fake.q_ned_frd_wxyz = Q_TRUE_NED
        fake.local_position_ned_m = frames.vector_enu_to_ned(P_TRUE_ENU)
        # PX4's estimate starts at its own origin, as the real one at rest
        fake.position_error_ned_m = tuple(-v for v in fake.local_position_ned_m)
        link = MavlinkLink(f"udpout:{fake.address}", 1, 191)
        core = RelayCore(RelayConfig(), CURVE, link, time.monotonic())
        try:
            return _loop(fake, core, vision, duration_s)
        finally:
            core.close()


def _loop(fake: FakePx4, core: RelayCore, vision: bool, duration_s: float):
    q_enu = frames.q_ned_frd_wxyz_to_enu_flu_xyzw(Q_TRUE_NED)
    deadline = time.monotonic() + 10.0
    while not (core.timesync.synced and core.status(time.monotonic()).local_position_age_s < 0.2):
        assert time.monotonic() < deadline, "no TIMESYNC answer or telemetry from the fake"
        core.tick(time.monotonic())
        time.sleep(0.005)
    start_err = _yaw_err_deg(core)
    t0 = next_s = time.monotonic()
    ok_since = done_s = None
    while time.monotonic() < t0 + duration_s:
        now = time.monotonic()
        if vision and now >= next_s:
            next_s += 0.02
            assert core.on_vision_pose(P_TRUE_ENU, q_enu, time.time_ns()), core.last_vision_problem
        core.tick(now)
        st = core.status(now)
        yaw_err = _yaw_err_deg(core)
        p_err = max(abs(a - b) for a, b in zip(st.local_position_enu_m, P_TRUE_ENU, strict=True))
        if yaw_err < 1.0 and p_err < 0.02 and st.local_position_age_s < 0.2:
            ok_since = ok_since or now
            if now - ok_since > 2.0:
                done_s = now - t0
                break
        else:
            ok_since = None
        time.sleep(0.005)
    return start_err, yaw_err, p_err, done_s, fake.vision_taken


def test_fed_vision_removes_the_fake_px4s_heading_error_as_the_real_px4s():
    """The bounds of test_vision_fusion_ties_px4s_heading_and_position_to_the_fed_pose: from
    25 deg, yaw within 1 deg and position within 2 cm for 2 s on end, reached within a few
    seconds (real PX4 SIH: 2.2 s)."""
    start_err, yaw_err, p_err, done_s, taken = _run(vision=True, duration_s=20.0)
    print("start", start_err, "yaw err", yaw_err, "pos err", p_err, "done", done_s, "taken", taken)
    assert start_err >= 20.0
    assert done_s is not None and done_s < 5.0, (yaw_err, p_err, done_s)
    assert taken > 100


def test_without_vision_the_heading_error_stays():
    start_err, yaw_err, p_err, done_s, taken = _run(vision=False, duration_s=2.0)
    assert taken == 0 and done_s is None
    assert abs(yaw_err - 25.0) < 0.01 and abs(start_err - 25.0) < 0.01, (start_err, yaw_err)
    assert p_err > 0.3
