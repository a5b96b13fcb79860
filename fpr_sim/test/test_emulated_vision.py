"""Parity with the real PX4's vision fusion test (fpr_mavlink_bridge test_px4_sitl): the
emulated PX4 answers the relay's TIMESYNC, takes its ODOMETRY as external vision, and only that
removes a heading error of its estimate (autopilot.initial_heading_error_deg)."""

from __future__ import annotations

import math
import os
import time
from dataclasses import replace

import pytest

os.environ.setdefault("MAVLINK20", "1")
from fpr_mavlink_bridge import frames  # noqa: E402
from fpr_mavlink_bridge.relay_core import MavlinkLink, RelayConfig, RelayCore  # noqa: E402
from fpr_mavlink_bridge.thrust_curve import ThrustCurve  # noqa: E402
from fpr_model.description import load_description  # noqa: E402
from fpr_sim.autopilot import ConfigError, OffboardConfig  # noqa: E402
from fpr_sim.core import SimConfig, Simulator  # noqa: E402
from fpr_sim.mavlink_endpoint import MavlinkEndpoint  # noqa: E402

CURVE = ThrustCurve(hover_thrust_n=10.297, hover_thrust_normalized=0.5961, mdl_fac=0.1)


def _yaw_ned(q_wxyz) -> float:
    w, x, y, z = q_wxyz
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _err_deg(a: float, b: float) -> float:
    return abs(math.degrees(math.atan2(math.sin(a - b), math.cos(a - b))))


def _run(vision: bool, sim_s: float):
    """Drone 1 of the 3dsr at rest; the relay feeds its true pose at 50 Hz of simulated time
    (or not). Returns (start error, last error [deg], simulated time [s] to 2 s on end within
    1 deg or None, ODOMETRY taken)."""
    cfg = replace(SimConfig(), offboard=OffboardConfig(initial_heading_error_deg=25.0))
    sim = Simulator(load_description("3dsr"), cfg)
    ep = MavlinkEndpoint(sim, 0)
    core = RelayCore(
        RelayConfig(), CURVE, MavlinkLink(f"udpout:127.0.0.1:{ep.port}", 1, 191), time.monotonic()
    )
    try:

        def pump():
            ep.poll()
            ep.send_due()
            core.tick(time.monotonic())

        def err():
            q_rep = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(
                core.status(time.monotonic()).q_enu_flu_xyzw
            )
            q_true = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(sim.drone_state(0).quat_xyzw)
            return _err_deg(_yaw_ned(q_rep), _yaw_ned(q_true))

        deadline = time.monotonic() + 10.0
        while not (
            core.timesync.synced and core.status(time.monotonic()).local_position_age_s < 0.2
        ):
            assert time.monotonic() < deadline, "no TIMESYNC answer or attitude from the sim"
            pump()
            time.sleep(0.002)
        start = err()
        t0, next_s, ok_since, done = sim.time_s, sim.time_s, None, None
        while sim.time_s < t0 + sim_s:
            if vision and sim.time_s >= next_s - 1e-9:
                next_s += 0.02
                s = sim.drone_state(0)
                assert core.on_vision_pose(s.position_m, s.quat_xyzw, time.time_ns())
            pump()
            sim.step_control_period()
            for _ in range(3):  # the sim's newest telemetry reaches the relay
                pump()
            e = err()
            if e < 1.0:
                ok_since = sim.time_s if ok_since is None else ok_since
                if sim.time_s - ok_since > 2.0:
                    done = sim.time_s - t0
                    break
            else:
                ok_since = None
        return start, e, done, ep.vision_taken
    finally:
        core.close()
        ep.close()


@pytest.mark.slow
def test_fed_vision_removes_the_emulated_px4s_heading_error_as_the_real_px4s():
    """The real-PX4 test's bounds: from 25 deg, yaw within 1 deg for 2 s on end, within a few
    seconds (real PX4 SIH: 2.2 s)."""
    start, e, done, taken = _run(vision=True, sim_s=20.0)
    print("start", start, "err", e, "done", done, "taken", taken)
    assert start >= 20.0
    assert done is not None and done < 5.0, (e, done)
    assert taken > 100


@pytest.mark.slow
def test_without_vision_the_emulated_heading_error_stays():
    start, e, done, taken = _run(vision=False, sim_s=2.0)
    assert taken == 0 and done is None
    assert abs(start - 25.0) < 0.5 and abs(e - 25.0) < 0.5, (start, e)


def test_heading_error_out_of_range_is_refused():
    with pytest.raises(ConfigError, match="initial_heading_error_deg"):
        OffboardConfig(initial_heading_error_deg=math.nan)
