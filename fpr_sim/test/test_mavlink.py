"""MAVLink conformance of the emulated PX4 against a client written here with pymavlink."""

import math
import os
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from fpr_model import quaternion as quat  # noqa: E402
from fpr_model.description import load_description  # noqa: E402
from fpr_sim.core import Simulator, hover_commands  # noqa: E402
from fpr_sim.mavlink_endpoint import MavlinkEndpoint  # noqa: E402

ml = mavutil.mavlink
DESC = load_description("3dsr")
# NED <- ENU and FLU -> FRD as matrices, written out here independently of fpr_mavlink_bridge
T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
T_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def ned_frd_wxyz(q_enu_flu_xyzw):
    r = T_NED_ENU @ quat.to_matrix(q_enu_flu_xyzw) @ T_FLU_FRD
    return quat.xyzw_to_wxyz(quat.from_matrix(r))


class Rig:
    """The simulator, one endpoint per drone and one pymavlink client per endpoint."""

    def __init__(self, key=None, client_key=None):
        self.sim = Simulator(DESC)
        self.eps = [MavlinkEndpoint(self.sim, i, signing_key=key) for i in range(self.sim.n)]
        self.clients = []
        for ep in self.eps:
            c = mavutil.mavlink_connection(
                f"udpout:127.0.0.1:{ep.port}", source_system=255, source_component=190
            )
            if client_key is not None:
                c.setup_signing(client_key, sign_outgoing=True)
            self.clients.append(c)
        self.inbox = [[] for _ in self.eps]

    def close(self):
        for c in self.clients:
            c.close()
        for ep in self.eps:
            ep.close()

    def pump(self, wall_s=0.02):
        """Exchange messages without advancing simulated time (bounded wall time)."""
        end = time.monotonic() + wall_s
        while True:
            for ep in self.eps:
                ep.poll()
                ep.send_due()
            for i, c in enumerate(self.clients):
                while (m := c.recv_match(blocking=False)) is not None:
                    self.inbox[i].append(m)
            if time.monotonic() >= end:
                return
            time.sleep(0.001)

    def wait(self, i, mtype, pred=lambda m: True, timeout_s=5.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for k, m in enumerate(self.inbox[i]):
                if m.get_type() == mtype and pred(m):
                    del self.inbox[i][: k + 1]
                    return m
            self.pump(0.005)
        return None

    def hello(self):
        for c in self.clients:
            c.mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        for i in range(len(self.eps)):
            assert self.wait(i, "HEARTBEAT") is not None

    def command(self, i, cmd, p1=0.0, p2=0.0, p3=0.0):
        self.clients[i].mav.command_long_send(i + 1, 1, cmd, 0, p1, p2, p3, 0, 0, 0, 0)
        ack = self.wait(i, "COMMAND_ACK", lambda m: m.command == cmd)
        assert ack is not None, "no COMMAND_ACK"
        return ack.result

    def send_setpoint(self, i, q_wxyz, thrust, mask=0, rates=(0.0, 0.0, 0.0)):
        tb = round(self.sim.time_s * 1000)
        self.clients[i].mav.set_attitude_target_send(
            tb, i + 1, 1, mask, [float(c) for c in q_wxyz], *rates, thrust
        )

    def fly(self, duration_s, setpoints):
        """Stream set-points (one per drone per control period) while stepping the sim."""
        for _ in range(round(duration_s / self.sim.cfg.control_period_s)):
            for i, sp in setpoints.items():
                self.send_setpoint(i, *sp)
            self.pump(0.0)
            self.sim.step_control_period()


@pytest.fixture
def rig():
    r = Rig()
    r.hello()
    yield r
    r.close()


def _hover_setpoints(sim, yaw0_rad=0.0):
    q0 = sim.fpr.nominal_configuration()
    sps = {}
    atts = []
    for i, (t, a) in enumerate(hover_commands(sim.fpr, q0)):
        if i == 0:  # yaw about the thrust axis: same force, clearly non-identity attitude
            a = quat.hamilton(a, quat.exp_map([0.0, 0.0, yaw0_rad]))
        atts.append(a)
        u, _ = sim.cfg.thrust_curve.normalized_from_newtons(t)
        sps[i] = (ned_frd_wxyz(a), u)
    return sps, atts


def test_heartbeat_is_px4(rig):
    rig.pump(0.01)
    rig.sim.run(1.0)
    hb = rig.wait(0, "HEARTBEAT")
    assert hb.autopilot == ml.MAV_AUTOPILOT_PX4 and hb.type == ml.MAV_TYPE_QUADROTOR
    assert hb.base_mode & ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED
    assert (hb.custom_mode >> 16) & 0xFF == 3  # POSCTL before the relay takes over
    assert hb.get_srcSystem() == 1


def test_arming_and_offboard_need_a_setpoint_stream(rig):
    arm = ml.MAV_CMD_COMPONENT_ARM_DISARM
    mode = ml.MAV_CMD_DO_SET_MODE
    custom = ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    prearm = ml.MAV_SYS_STATUS_PREARM_CHECK
    rig.sim.run(0.6)  # SYS_STATUS at 2 Hz of simulated time
    # PX4's pre-arm health bit (SYS_STATUS) says what an arm would answer: not yet
    assert rig.wait(0, "SYS_STATUS", lambda m: not m.onboard_control_sensors_health & prearm)
    assert rig.command(0, arm, 1.0) == ml.MAV_RESULT_TEMPORARILY_REJECTED
    assert rig.command(0, mode, custom, 6) == ml.MAV_RESULT_TEMPORARILY_REJECTED
    assert rig.command(0, 12345) == ml.MAV_RESULT_UNSUPPORTED
    sps, _ = _hover_setpoints(rig.sim)
    rig.fly(0.3, sps)
    assert rig.command(0, mode, custom, 6) == ml.MAV_RESULT_TEMPORARILY_REJECTED  # < 0.5 s
    rig.fly(0.5, sps)
    # streaming (the 1.0 s SYS_STATUS): an arm would be accepted, and the bit says so
    assert rig.wait(0, "SYS_STATUS", lambda m: m.onboard_control_sensors_health & prearm)
    assert rig.command(0, arm, 1.0) == ml.MAV_RESULT_ACCEPTED
    assert rig.command(0, mode, custom, 6) == ml.MAV_RESULT_ACCEPTED
    rig.fly(1.0, sps)
    hb = rig.wait(0, "HEARTBEAT", lambda m: m.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and (hb.custom_mode >> 16) & 0xFF == 6


def _take_off(rig, sps):
    rig.fly(0.6, sps)
    for i in range(rig.sim.n):
        assert rig.command(i, ml.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == ml.MAV_RESULT_ACCEPTED
        r = rig.command(i, ml.MAV_CMD_DO_SET_MODE, ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
        assert r == ml.MAV_RESULT_ACCEPTED
    rig.fly(0.01, sps)
    assert not rig.sim.on_stand  # all armed in OFFBOARD: the stand lets go


def test_setpoints_applied_in_ned_frd(rig):
    sps, atts = _hover_setpoints(rig.sim, yaw0_rad=math.radians(40.0))
    _take_off(rig, sps)
    rig.fly(3.0, sps)  # PX4's default yaw loop is slow: a 40 deg yaw step takes seconds
    s = rig.sim.drone_state(0)
    # the drone's true attitude (ENU/FLU) is the set-point sent in NED/FRD
    err = quat.log_map(quat.hamilton(quat.conjugate(s.quat_xyzw), atts[0]))
    assert np.linalg.norm(err) < math.radians(1.0), np.degrees(err)
    z_err = np.cross(quat.to_matrix(s.quat_xyzw)[:, 2], quat.to_matrix(atts[0])[:, 2])
    assert np.linalg.norm(z_err) < math.radians(0.2)  # thrust axis
    assert abs(quat.quat_to_rpy(s.quat_xyzw)[2] - math.radians(40.0)) < math.radians(1.5)
    # thrust: PX4 normalized thrust through the shared curve
    u = sps[0][1]
    assert s.thrust_n == pytest.approx(
        rig.sim.cfg.thrust_curve.newtons_from_normalized(u), rel=1e-3
    )
    # telemetry comes back in NED/FRD
    rig.pump(0.0)
    assert rig.wait(0, "SYS_STATUS").voltage_battery == 12600
    rig.inbox[0].clear()
    rig.sim.run(0.05)
    aq = rig.wait(0, "ATTITUDE_QUATERNION")
    got = np.array([aq.q1, aq.q2, aq.q3, aq.q4])
    want = ned_frd_wxyz(rig.sim.drone_state(0).quat_xyzw)
    assert min(np.abs(got - want).max(), np.abs(got + want).max()) < 0.02
    lp = rig.wait(0, "LOCAL_POSITION_NED")
    p = rig.sim.drone_state(0).position_m
    assert lp.x == pytest.approx(p[1], abs=0.01) and lp.y == pytest.approx(p[0], abs=0.01)
    assert lp.z == pytest.approx(-p[2], abs=0.01)


def test_type_mask_attitude_ignored_flies_body_rates(rig):
    sps, _ = _hover_setpoints(rig.sim)
    _take_off(rig, sps)
    mask = 128  # ATTITUDE_IGNORE: body rates (FRD) are the set-point
    rates = dict(sps)
    rates[0] = (sps[0][0], sps[0][1], mask, (0.0, 0.0, 0.5))  # yaw rate +0.5 FRD = -0.5 FLU
    rig.fly(0.6, rates)
    w = rig.sim.drone_state(0).omega_body_rad_s
    assert w[2] == pytest.approx(-0.5, abs=0.05)
    assert abs(w[0]) < 0.05 and abs(w[1]) < 0.05


def test_offboard_loss_failsafe_after_com_of_loss_t(rig):
    sps, _ = _hover_setpoints(rig.sim)
    _take_off(rig, sps)
    sm = rig.sim.px4[0]
    others = {k: v for k, v in sps.items() if k != 0}
    rig.fly(0.9, others)  # drone 1 silent for 0.9 s < COM_OF_LOSS_T = 1 s
    assert sm.mode_name == "OFFBOARD"
    rig.fly(0.2, others)
    # PX4's default COM_OBL_RC_ACT 0: Position mode, a blind descent without RC
    assert sm.mode_name == "POSCTL" and sm.landing
    assert rig.sim.px4[1].mode_name == "OFFBOARD"
    rig.inbox[0].clear()
    rig.sim.run(1.0)
    hb = rig.wait(0, "HEARTBEAT")
    assert (hb.custom_mode >> 16) & 0xFF == 3


def test_wrongly_signed_message_is_rejected():
    key = bytes(range(32))
    good = Rig(key=key, client_key=key)
    bad = Rig(key=key, client_key=bytes(32 * [7]))
    try:
        good.hello()
        arm = ml.MAV_CMD_COMPONENT_ARM_DISARM
        assert good.command(0, arm, 1.0) == ml.MAV_RESULT_TEMPORARILY_REJECTED
        for c in bad.clients:
            c.mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        bad.send_setpoint(0, (1.0, 0.0, 0.0, 0.0), 0.5)
        bad.pump(0.2)
        assert bad.eps[0].signature_rejected_count >= 2
        assert bad.eps[0].setpoints_received == 0
        assert bad.sim.px4[0].last_setpoint is None
        # the impostor cannot read anything either: our replies are signed with our key
        assert all(m.get_type() == "BAD_DATA" for m in bad.inbox[0])
        assert good.eps[0].signature_rejected_count == 0
    finally:
        good.close()
        bad.close()


def test_held_setpoints_take_effect_only_when_released():
    """hold_setpoints (the pipelined lockstep): a set-point reaches the autopilot when release()
    passes its stamp, the newest released one in force; later-stamped ones stay held, while the
    gate already sees their stamp."""
    sim = Simulator(DESC)
    ep = MavlinkEndpoint(sim, 0, hold_setpoints=True)
    client = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{ep.port}", source_system=255, source_component=190
    )
    try:
        tilt = quat.rpy_to_quat(math.radians(10.0), math.radians(-5.0), math.radians(30.0))
        level = quat.rpy_to_quat(0.0, 0.0, math.radians(30.0))
        for stamp_ms, att, thrust in ((100, tilt, 0.4), (105, level, 0.6)):
            client.mav.set_attitude_target_send(
                stamp_ms, 1, 1, 0, [float(c) for c in ned_frd_wxyz(att)], 0.0, 0.0, 0.0, thrust
            )
        end = time.monotonic() + 5.0
        while ep.last_setpoint_stamp_s < 0.105 and time.monotonic() < end:
            ep.poll()
            time.sleep(0.001)
        assert ep.last_setpoint_stamp_s == pytest.approx(0.105)  # the gate knows both
        assert sim.px4[0].last_setpoint is None  # the autopilot has neither yet
        assert ep.release(0.099) == 0 and sim.px4[0].last_setpoint is None
        assert ep.release(0.1005) == 1
        sp = sim.px4[0].last_setpoint
        assert sp.thrust_normalized == pytest.approx(0.4)
        err = quat.log_map(quat.hamilton(quat.conjugate(sp.attitude_xyzw), tilt))
        assert np.linalg.norm(err) < 1e-5
        assert ep.release(0.1055) == 1
        assert sim.px4[0].last_setpoint.thrust_normalized == pytest.approx(0.6)
        assert ep.release(1.0) == 0 and ep.setpoints_received == 2
    finally:
        client.close()
        ep.close()


def test_setpoint_stamped_beyond_the_simulated_time_is_dropped():
    """Lockstep (stamp_window_s set): a SET_ATTITUDE_TARGET whose time_boot_ms is 1014 s ahead
    of the simulated time neither moves the stamp the lockstep waits on nor reaches the
    autopilot; the next one stamped now does both."""
    sim = Simulator(DESC)
    ep = MavlinkEndpoint(sim, 0)
    ep.stamp_window_s = 0.05
    client = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{ep.port}", source_system=255, source_component=190
    )
    try:
        level = [float(c) for c in ned_frd_wxyz(quat.rpy_to_quat(0.0, 0.0, 0.0))]
        client.mav.set_attitude_target_send(1_014_000, 1, 1, 0, level, 0.0, 0.0, 0.0, 0.5)
        end = time.monotonic() + 5.0
        while ep.future_stamp_count == 0 and time.monotonic() < end:
            ep.poll()
            time.sleep(0.001)
        assert ep.future_stamp_count == 1 and ep.last_setpoint_stamp_s == -math.inf
        assert sim.px4[0].last_setpoint is None and sim.px4[0].rejected_setpoints == 1
        client.mav.set_attitude_target_send(
            round(sim.time_s * 1000), 1, 1, 0, level, 0.0, 0.0, 0.0, 0.5
        )
        end = time.monotonic() + 5.0
        while sim.px4[0].last_setpoint is None and time.monotonic() < end:
            ep.poll()
            time.sleep(0.001)
        assert sim.px4[0].last_setpoint is not None
        assert ep.last_setpoint_stamp_s == pytest.approx(sim.time_s)
    finally:
        client.close()
        ep.close()


def test_one_peer_owns_the_link_and_garbage_is_counted(rig):
    """Issue 26, item 6: a stranger's datagrams are dropped and counted and it never becomes
    a receiver of telemetry; a truncated frame is not joined to the next datagram (the valid
    frame behind it is handled at once); the counts are reported."""
    import socket

    ep = rig.eps[0]
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.settimeout(0.05)
    probe = mavutil.mavlink.MAVLink(None, srcSystem=205, srcComponent=1)
    hb = probe.heartbeat_encode(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(probe)
    disarm = probe.command_long_encode(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, *[0.0] * 7)
    for _ in range(5):
        stranger.sendto(hb, ("127.0.0.1", ep.port))
    stranger.sendto(disarm.pack(probe), ("127.0.0.1", ep.port))
    rig.pump(0.3)
    got = []
    try:
        while True:
            got.append(stranger.recv(65535))
    except TimeoutError:
        pass
    assert ep.foreign_datagrams == 6 and not got
    # the owner's link: a truncated frame, then a whole one in the next datagram
    c = rig.clients[0]
    whole = c.mav.command_long_encode(1, 1, ml.MAV_CMD_DO_SET_MODE, 0, 1.0, 3.0, *[0.0] * 5)
    frame = whole.pack(c.mav)
    c.write(frame[:9])
    c.write(frame)
    ack = rig.wait(0, "COMMAND_ACK", lambda m: m.command == ml.MAV_CMD_DO_SET_MODE)
    assert ack is not None and ep.truncated_frames == 1
    report = ep.garbage_report()
    assert "1 truncated frames" in report and "6 datagrams from a stranger" in report
    stranger.close()


def test_attitude_loop_and_telemetry_use_the_heading_estimate(rig):
    """A heading error of drone 1's estimate (autopilot.initial_heading_error_deg): it flies
    the set-point's heading in its estimate, so its true heading is off by minus the error, and
    it reports the estimate (the set-point's heading)."""
    rig.sim.px4[0].heading_error_rad = math.radians(10.0)
    sps, atts = _hover_setpoints(rig.sim, yaw0_rad=math.radians(40.0))
    _take_off(rig, sps)
    rig.fly(3.0, sps)
    yaw_true = quat.quat_to_rpy(rig.sim.drone_state(0).quat_xyzw)[2]  # ENU, about up
    assert abs(yaw_true - math.radians(40.0 + 10.0)) < math.radians(1.5), math.degrees(yaw_true)
    rig.inbox[0].clear()
    rig.sim.run(0.05)
    att = rig.wait(0, "ATTITUDE")
    # NED yaw = 90 deg - ENU yaw: the estimate's heading is the set-point's
    assert abs(math.degrees(att.yaw) - (90.0 - 40.0)) < 1.5, math.degrees(att.yaw)
