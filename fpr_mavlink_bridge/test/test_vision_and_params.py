"""External vision (ODOMETRY content, TIMESYNC offset) and the PX4 parameter check, without PX4."""

from __future__ import annotations

import math

import pytest

from fpr_mavlink_bridge import frames
from fpr_mavlink_bridge.relay_core import (
    PX4_REQUIREMENTS,
    VISION_REQUIREMENTS,
    px4_param_problems,
)
from fpr_mavlink_bridge.vision import TimeSync, odometry_from_pose, pose_covariance


def test_odometry_is_the_pose_in_ned_frd_with_its_covariance():
    yaw = math.radians(30.0)  # ENU yaw 30 deg = heading 60 deg in NED
    q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    odo = odometry_from_pose((1.0, 2.0, 0.5), q, 123, 0.01, 0.02)
    assert odo.p_ned_m == pytest.approx((2.0, 1.0, -0.5))
    w, x, y, z = odo.q_ned_frd_wxyz
    heading = math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    assert heading == pytest.approx(60.0)
    assert odo.q_ned_frd_wxyz == pytest.approx(frames.q_enu_flu_xyzw_to_ned_frd_wxyz(q))
    cov = odo.pose_covariance
    assert len(cov) == 21 and cov[0] == cov[6] == cov[11] == pytest.approx(1e-4)
    assert cov[15] == cov[18] == cov[20] == pytest.approx(4e-4) and cov[1] == 0.0
    assert pose_covariance(0.01, 0.02) == cov


@pytest.mark.parametrize(
    "p, q, why",
    [
        ((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), "position"),
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 2.0), "unit quaternion"),
        ((0.0, 0.0, 0.0), (0.0, 0.0, math.inf, 1.0), "attitude"),
    ],
)
def test_a_bad_pose_is_refused_naming_it(p, q, why):
    with pytest.raises(ValueError, match=why):
        odometry_from_pose(p, q, 0, 0.01, 0.02)


def test_timesync_keeps_the_fastest_round_trip():
    ts = TimeSync()
    assert not ts.synced
    with pytest.raises(ValueError, match="TIMESYNC"):
        _ = ts.offset_ns
    # PX4 clock = ours - 1000 s; a slow answer (8 ms) then a fast one (1 ms)
    off = -1_000_000_000_000
    t = 2_000_000_000_000  # our clock [ns]
    assert ts.on_reply(t + off + 4_000_000 + 3_000, t, t + 8_000_000)  # 3 us asymmetry
    assert ts.on_reply(t + off + 500_000, t, t + 1_000_000)
    assert ts.offset_ns == off and ts.rtt_ns == 1_000_000
    assert ts.to_px4_us(t) == (t + off) // 1000
    assert not ts.on_reply(5, 1_000, 1_000 + 10**9)  # a round trip of 1 s is refused
    assert ts.rejected == 1


def test_px4_parameter_check_names_value_and_needed_value():
    stock = {"COM_OBL_RC_ACT": 0, "COM_FAIL_ACT_T": 5.0, "COM_OF_LOSS_T": 1.0}
    problems = px4_param_problems(stock)
    assert problems[0].startswith("COM_OBL_RC_ACT = 0, needed 4 (offboard loss -> AUTO.LAND")
    assert problems[1].startswith("COM_FAIL_ACT_T = 5, needed 0")
    assert problems[2].startswith("COM_DISARM_PRFLT: not read from PX4")
    assert len(problems) == 3
    good = {r.name: r.wanted for r in PX4_REQUIREMENTS + VISION_REQUIREMENTS}
    assert px4_param_problems(good, PX4_REQUIREMENTS + VISION_REQUIREMENTS) == []
    good["EKF2_EV_CTRL"] = 15  # velocity too: still fuses position and yaw
    assert px4_param_problems(good, VISION_REQUIREMENTS) == []
    good["EKF2_EV_CTRL"] = 3  # no yaw: the heading error stays
    assert "EKF2_EV_CTRL = 3, needed 11" in px4_param_problems(good, VISION_REQUIREMENTS)[0]
