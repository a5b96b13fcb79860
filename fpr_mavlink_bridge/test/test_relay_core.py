"""The relay core against a pymavlink fake PX4 on loopback UDP (no ROS, no simulator)."""

from __future__ import annotations

import math
import os
import random
import socket
import time
from dataclasses import replace

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from fpr_mavlink_bridge import frames, px4  # noqa: E402
from fpr_mavlink_bridge.fake_px4 import FakePx4  # noqa: E402
from fpr_mavlink_bridge.relay_core import (  # noqa: E402
    ATTITUDE_THRUST_TYPE_MASK,
    LINK_LOST,
    LINK_OK,
    Command,
    CommandRejected,
    ConfigError,
    MavlinkLink,
    RelayConfig,
    RelayCore,
    mavlink,
    parse_connection,
    read_signing_key,
    validate_command,
)
from fpr_mavlink_bridge.test.rotations import q_xyzw_from_rpy  # noqa: E402
from fpr_mavlink_bridge.thrust_curve import ThrustCurve  # noqa: E402

CURVE = ThrustCurve(hover_thrust_n=10.297, hover_thrust_normalized=0.5961, mdl_fac=0.1)
CFG = RelayConfig(offboard_min_stream_s=0.3, ack_timeout_s=0.1, max_retries=2)
P_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
P_FLU_FRD = np.diag([1.0, -1.0, -1.0])


Q_TILTED = q_xyzw_from_rpy(math.radians(10), math.radians(-5), math.radians(30))
CMD = Command(0, "drone1", 10.297, Q_TILTED)


def make_core(connection, cfg=CFG, key=None, enabled=True):
    link = MavlinkLink(connection, 1, 191, signing_key=key)
    core = RelayCore(cfg, CURVE, link, time.monotonic())
    core.set_streaming_enabled(enabled, time.monotonic())
    return core


def drive(core, duration_s, cmd=None, cmd_rate_hz=100.0, until=None):
    """Run the core's timer loop (and a command source) for at most duration_s."""
    t_end = time.monotonic() + duration_s
    next_cmd = time.monotonic()
    while time.monotonic() < t_end:
        now = time.monotonic()
        if cmd is not None and now >= next_cmd:
            core.on_command(cmd, now)
            next_cmd += 1.0 / cmd_rate_hz
        core.tick(now)
        if until is not None and until():
            return True
        time.sleep(0.002)
    return until() if until is not None else True


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


# --- pure checks --------------------------------------------------------------------------------
def test_validate_command_accepts_and_normalizes():
    q = validate_command(replace(CMD, q_enu_flu_xyzw=tuple(1.004 * v for v in Q_TILTED)), CFG)
    assert math.sqrt(sum(v * v for v in q)) == pytest.approx(1.0)
    assert q == pytest.approx(Q_TILTED)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"thrust_n": math.nan}, "not finite"),
        ({"thrust_n": math.inf}, "not finite"),
        ({"thrust_n": -0.5}, "negative"),
        ({"thrust_n": 1e4}, "max_command_thrust_n"),
        ({"q_enu_flu_xyzw": (0.0, 0.0, 0.0, 0.0)}, "unit quaternion"),
        ({"q_enu_flu_xyzw": (0.0, 0.0, 0.5, 0.5)}, "unit quaternion"),
        ({"q_enu_flu_xyzw": (0.0, math.nan, 0.0, 1.0)}, "non-finite"),
        ({"drone_index": 2}, "drone_index"),
        ({"drone_name": "drone3"}, "drone_name"),
    ],
)
def test_validate_command_rejects_with_reason(change, reason):
    with pytest.raises(CommandRejected, match=reason):
        validate_command(replace(CMD, **change), CFG)


def test_parse_connection():
    assert parse_connection("/dev/ttyAMA0:921600") == ("/dev/ttyAMA0", 921600)
    assert parse_connection("udpin:0.0.0.0:14540") == ("udpin:0.0.0.0:14540", None)
    assert parse_connection("udpout:127.0.0.1:14580") == ("udpout:127.0.0.1:14580", None)
    for bad in ["", "/dev/ttyAMA0", "udpout:127.0.0.1", "carrier-pigeon"]:
        with pytest.raises(ConfigError, match="connection"):
            parse_connection(bad)


def test_config_errors_name_the_parameter():
    for change, name in [
        ({"heartbeat_rate_hz": 1.0}, "heartbeat_rate_hz"),
        ({"command_timeout_s": 0.001}, "command_timeout_s"),
        ({"link_lost_after_s": 1.0}, "link_lost_after_s"),
        ({"setpoint_rate_hz": 1.0}, "setpoint_rate_hz"),
        ({"drone_name": ""}, "drone_name"),
    ]:
        with pytest.raises(ConfigError, match=name):
            replace(CFG, **change).validate()


def test_read_signing_key(tmp_path):
    key = bytes(range(32))
    (tmp_path / "raw.key").write_bytes(key)
    (tmp_path / "hex.key").write_text(key.hex() + "\n")
    (tmp_path / "short.key").write_bytes(b"123")
    assert read_signing_key(tmp_path / "raw.key") == key
    assert read_signing_key(tmp_path / "hex.key") == key
    with pytest.raises(ConfigError, match="signing_key_file"):
        read_signing_key(tmp_path / "short.key")
    with pytest.raises(ConfigError, match="cannot read"):
        read_signing_key(tmp_path / "absent.key")
    # the emulated PX4's key (fpr_sim) is read by the same function, naming its parameter
    with pytest.raises(ConfigError, match="^mavlink_signing_key_file = .*expected 32 raw"):
        read_signing_key(tmp_path / "short.key", "mavlink_signing_key_file")
    # a key of the wrong length never reaches pymavlink's signing (the link's, the sim's setup)
    with pytest.raises(ConfigError, match="^signing_key_file: key must be 32 bytes, got 31"):
        MavlinkLink(f"udpout:127.0.0.1:{free_udp_port()}", 1, 191, signing_key=bytes(31))


# --- on the wire --------------------------------------------------------------------------------
def test_heartbeat_rate_type_mask_quaternion_and_thrust_on_the_wire():
    with FakePx4() as fake:
        core = make_core(f"udpout:{fake.address}")
        drive(core, 2.6, cmd=CMD)
        core.close()
        hbs = [r for r in fake.messages("HEARTBEAT")]
        sps = fake.messages("SET_ATTITUDE_TARGET")
    assert hbs and sps
    # heartbeat >= 2 Hz, from an onboard controller, MAVLink 2
    span = hbs[-1].t - hbs[0].t
    rate = (len(hbs) - 1) / span
    assert 1.8 <= rate <= 2.4, f"heartbeat rate {rate:.2f} Hz ({len(hbs)} in {span:.2f} s)"
    hb = hbs[0].msg
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 191
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 frame marker
    # set-points: attitude + thrust, body rates ignored, addressed to the autopilot
    sp = sps[-1].msg
    assert sp.type_mask == ATTITUDE_THRUST_TYPE_MASK == 0b0000_0111
    assert (sp.target_system, sp.target_component) == (1, 1)
    assert sp.get_msgbuf()[0] == 0xFD
    # attitude: independently, R_ned_frd = P_ned_enu R_enu_flu P_flu_frd
    q_wire_xyzw = frames.wxyz_to_xyzw(sp.q)
    r_wire = frames.rotation_matrix_xyzw(q_wire_xyzw)
    r_expected = P_NED_ENU @ frames.rotation_matrix_xyzw(Q_TILTED) @ P_FLU_FRD
    np.testing.assert_allclose(r_wire, r_expected, atol=1e-6)  # float32 on the wire
    assert sp.q[0] >= 0.0 and abs(sp.q[3]) > 0.1  # not identity, w first
    # thrust: hover thrust maps to the hover calibration point
    assert sp.thrust == pytest.approx(0.5961, abs=1e-5)
    assert all(math.isfinite(r.msg.thrust) and all(map(math.isfinite, r.msg.q)) for r in sps)
    # streamed at >= the command rate (100 Hz here), not just once
    assert len(sps) > 150


def test_local_position_ned_reaches_the_status_in_enu_and_a_nan_one_is_not_kept():
    with FakePx4() as fake:
        core = make_core(f"udpout:{fake.address}")
        st = core.status(time.monotonic())
        assert all(math.isnan(c) for c in st.local_position_enu_m)
        assert st.local_position_age_s == math.inf
        fake.local_position_ned_m = (1.5, -2.0, -0.75)  # north, east, down
        fake.local_velocity_ned_m_s = (0.25, 0.5, 0.125)
        assert drive(
            core,
            3.0,
            until=lambda: core.status(time.monotonic()).local_position_age_s < 0.5,
        ), "no LOCAL_POSITION_NED reached the relay"
        st = core.status(time.monotonic())
        assert st.local_position_enu_m == pytest.approx((-2.0, 1.5, 0.75))  # east, north, up
        assert st.local_velocity_enu_m_s == pytest.approx((0.5, 0.25, -0.125))
        fake.local_position_ned_m = (math.nan, 0.0, 0.0)
        drive(core, 0.5)
        st = core.status(time.monotonic())
        core.close()
    assert st.local_position_enu_m == pytest.approx((-2.0, 1.5, 0.75))
    assert st.local_position_age_s > 0.3  # the NaN estimates did not refresh it


def test_watchdog_stops_stream_and_never_replays_a_stale_setpoint():
    with FakePx4() as fake:
        fake.armed = fake.taken_off = True  # in the air: the end of the stream is an error
        core = make_core(f"udpout:{fake.address}")
        drive(core, 0.5, cmd=CMD)
        t_last_cmd = time.monotonic()
        core.on_command(CMD, t_last_cmd)
        drive(core, 0.6)  # command source silent
        st = core.status(time.monotonic())
        events = core.drain_events()
        sps = fake.messages("SET_ATTITUDE_TARGET")
        # a fresh command resumes the stream
        drive(core, 0.2, cmd=CMD)
        resumed = core.status(time.monotonic()).streaming
        core.close()
    last_sp = max(r.t for r in sps)
    assert last_sp <= t_last_cmd + CFG.command_timeout_s + 0.02
    assert not st.streaming and st.watchdog_trip_count == 1
    assert st.last_command_age_s > 0.5
    assert any(level == "error" and "watchdog" in text for level, text in events)
    assert resumed


def test_the_sent_hook_sees_each_setpoint_sent_with_its_stamp_and_no_refused_one():
    with FakePx4() as fake:
        core = make_core(f"udpout:{fake.address}")
        sent: list[float] = []
        core.on_setpoint_sent = sent.append
        now = time.monotonic()
        assert core.on_command(replace(CMD, stamp_s=12.345), now)
        assert not core.on_command(replace(CMD, thrust_n=math.nan, stamp_s=12.350), now)
        core.close()
    # the valid command was sent at once from on_command; the NaN one never reached the wire
    assert sent == [12.345]
    assert core.setpoints_sent == 1


def _order_core(fake):
    """A streaming core whose sent set-points' stamps are recorded in core.sent_stamps."""
    core = make_core(f"udpout:{fake.address}")
    core.sent_stamps = []
    core.on_setpoint_sent = core.sent_stamps.append
    return core


def _at(stamp_s, **change):
    return replace(CMD, stamp_s=stamp_s, **change)


def test_a_batch_forwards_its_newest_accepted_command_in_order():
    with FakePx4() as fake:
        core = _order_core(fake)
        now = time.monotonic()
        assert core.on_commands([(_at(1.00), ""), (_at(1.01), "")], now)
        # the newest by stamp, not the last taken from the queue
        assert core.on_commands([(_at(1.03), ""), (_at(1.02), "")], now)
        assert core.on_commands([(_at(1.03), "")], now)  # the same stamp again: in order
        assert not core.on_commands([], now)
        core.close()
    assert core.sent_stamps == [1.01, 1.03, 1.03]
    assert core.rejected_command_count == 0


def test_a_command_stamped_before_the_last_forwarded_is_rejected_out_of_order():
    with FakePx4() as fake:
        core = _order_core(fake)
        now = time.monotonic()
        assert core.on_commands([(_at(2.0), "")], now)
        assert not core.on_commands([(_at(1.0), ""), (_at(1.5), "")], now)
        rejection = core.last_rejection
        assert core.on_commands([(_at(2.1), "")], now)
        core.close()
    assert core.sent_stamps == [2.0, 2.1]
    assert core.rejected_command_count == 1  # the batch's newest, once
    assert rejection.startswith("stamp_out_of_order: stamp 1.500000 s is before"), rejection
    assert "(2.000000 s)" in rejection


def test_a_new_time_base_resets_the_order():
    with FakePx4() as fake:
        core = _order_core(fake)
        now = time.monotonic()
        assert core.on_commands([(_at(500.0), "")], now)
        # a restarted simulator: the window re-anchored on its new stamps
        assert core.on_commands([(_at(0.5), "")], now, new_time_base=True)
        assert core.on_commands([(_at(0.6), "")], now)
        assert not core.on_commands([(_at(0.55), "")], now)  # ordered again on the new base
        core.close()
    assert core.sent_stamps == [500.0, 0.5, 0.6]
    assert core.last_rejection.startswith("stamp_out_of_order")


def test_a_rejected_command_never_moves_the_order():
    with FakePx4() as fake:
        core = _order_core(fake)
        now = time.monotonic()
        assert core.on_commands([(_at(3.0), "")], now)
        # rejected on its stamp by the node's window: counted with the node's reason
        far = "stamp_from_future: stamp 1000.000000 s is 997 s ahead"
        assert not core.on_commands([(_at(1000.0), far)], now)
        assert core.last_rejection == far
        # rejected on its content by the core (NaN thrust), stamped after the last forwarded
        assert not core.on_commands([(_at(4.0, thrust_n=math.nan), "")], now)
        # a stamp that cannot be ordered
        assert not core.on_commands([(_at(math.nan), "")], now)
        assert "stamp_not_finite" in core.last_rejection
        # neither moved the order: the next good command, older than both, is forwarded
        assert core.on_commands([(_at(3.1), "")], now)
        # a batch's rejected member does not stand for its newest either
        assert core.on_commands([(_at(3.2), ""), (_at(9.0), far)], now)
        assert core.on_commands([(_at(3.3), "")], now)
        core.close()
    assert core.sent_stamps == [3.0, 3.1, 3.2, 3.3]
    assert core.rejected_command_count == 4


def test_a_suspended_relay_reads_its_queued_commands_before_the_watchdog_decides():
    # On waking, the executor runs the relay's timers before its command subscription: a
    # relay that was not running itself must not call the commands waiting in its queue stale.
    with FakePx4() as fake:
        core = make_core(f"udpout:{fake.address}")
        drive(core, 0.3, cmd=CMD)
        sent = []
        orig = core._send_setpoint
        core._send_setpoint = lambda sp, now: (sent.append(now), orig(sp, now))
        time.sleep(0.4)  # suspended; the controller's next command waits in the queue
        wake = time.monotonic()
        core.tick(wake)
        held = core.status(wake)
        core.on_command(CMD, wake + 0.001)  # the queued command, read after the timers
        after = core.status(wake + 0.002)
        # suspended again, and this time no command is queued: it trips one period later
        time.sleep(0.4)
        wake2 = time.monotonic()
        core.tick(wake2)
        held2 = core.status(wake2).streaming
        late = wake2 + 1.0 / CFG.setpoint_rate_hz + 1e-3
        core.tick(late)
        tripped = core.status(late)
        events = core.drain_events()
        core.close()
    assert held.streaming and held.watchdog_trip_count == 0
    assert wake not in sent  # the stale set-point was not sent while the decision was held
    assert sent and sent[0] == wake + 0.001  # the queued command went out as soon as read
    assert after.streaming and after.watchdog_trip_count == 0
    assert held2 and wake2 not in sent
    assert not tripped.streaming and tripped.watchdog_trip_count == 1
    assert core.stall_count == 2
    assert sum("relay not running" in text for _, text in events) == 2


def test_arms_and_enters_offboard_against_fake_px4():
    with FakePx4() as fake:
        core = make_core(f"udpout:{fake.address}")
        assert drive(core, 3.0, until=lambda: core.status(time.monotonic()).link == LINK_OK)
        # no stream yet -> refused without asking PX4 (it would deny anyway)
        req = core.request_offboard(time.monotonic())
        assert req.done and not req.success and "no fresh command" in req.message
        drive(core, 0.1, cmd=CMD)
        early = core.request_offboard(time.monotonic())
        assert early.done and not early.success and "offboard_min_stream_s" in early.message
        # early is not an error (the caller retries); no stream at all is
        levels = {text: level for level, text in core.drain_events() if "refused" in text}
        assert levels[early.message] == "info" and levels[req.message] == "error", levels
        drive(core, CFG.offboard_min_stream_s, cmd=CMD)
        req = core.request_offboard(time.monotonic())
        assert drive(core, 2.0, cmd=CMD, until=lambda: req.done)
        assert req.success, req.message
        arm = core.request_arm(True, time.monotonic())
        assert drive(core, 2.0, cmd=CMD, until=lambda: arm.done)
        assert arm.success, arm.message
        assert fake.armed and fake.offboard
        assert drive(core, 2.0, cmd=CMD, until=lambda: core.status(time.monotonic()).armed)
        st = core.status(time.monotonic())
        assert st.offboard_active and st.flight_mode == "OFFBOARD"
        # DO_SET_MODE as PX4 expects it
        set_mode = [r.msg for r in fake.commands if r.msg.command == mavlink.MAV_CMD_DO_SET_MODE]
        assert set_mode[-1].param1 == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert set_mode[-1].param2 == 6
        # AUTO.LAND on request (an abort): DO_SET_MODE main 4 / sub 6, PX4 leaves OFFBOARD now
        land = core.request_land(time.monotonic())
        assert drive(core, 2.0, cmd=CMD, until=lambda: land.done)
        assert land.success, land.message
        set_mode = [r.msg for r in fake.commands if r.msg.command == mavlink.MAV_CMD_DO_SET_MODE]
        assert (set_mode[-1].param1, set_mode[-1].param2, set_mode[-1].param3) == (
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            4,
            6,
        )
        assert not fake.offboard
        fake.send_heartbeat_now()
        drive(core, 0.3, cmd=CMD)
        assert core.status(time.monotonic()).flight_mode == "AUTO.LAND"
        # the controller stops once AUTO.LAND flies (the director's landing): the watchdog
        # stops the stream, and that is no error (no failsafe involved)
        core.drain_events()
        drive(core, CFG.command_timeout_s + 0.3)
        trips = [(lv, t) for lv, t in core.drain_events() if t.startswith("watchdog")]
        assert len(trips) == 1 and trips[0][0] == "info" and "AUTO.LAND" in trips[0][1], trips
        assert core.status(time.monotonic()).landing_commanded
        drive(core, 0.3, cmd=CMD)  # streaming again, for the rest
        fake.custom_mode = px4.custom_mode(px4.MAIN_MODE_OFFBOARD)  # back, for the rest
        core.request_offboard(time.monotonic())  # a new OFFBOARD phase: a lost stream is an error
        assert not core.status(time.monotonic()).landing_commanded
        # the command source goes silent: stream stops, PX4's failsafe leaves OFFBOARD
        drive(core, 1.5, until=lambda: not fake.offboard)
        assert not fake.offboard
        fake.send_heartbeat_now()
        drive(core, 0.3)
        st = core.status(time.monotonic())
        assert not st.streaming and not st.offboard_active and st.flight_mode == "AUTO.LAND"
        core.close()


def test_inactive_relay_sends_heartbeats_but_no_setpoints():
    with FakePx4() as fake:
        core = make_core(f"udpout:{fake.address}", enabled=False)
        drive(core, 0.8, cmd=CMD)
        st = core.status(time.monotonic())
        core.close()
        assert fake.messages("HEARTBEAT") and not fake.messages("SET_ATTITUDE_TARGET")
    assert not st.streaming and st.watchdog_trip_count == 0


def test_ack_less_autopilot_gets_bounded_retries():
    with FakePx4(ack_policy="none") as fake:
        core = make_core(f"udpout:{fake.address}")
        assert drive(core, 3.0, until=lambda: core.status(time.monotonic()).link == LINK_OK)
        t0 = time.monotonic()
        req = core.request_arm(True, t0)
        assert drive(core, 3.0, until=lambda: req.done)
        elapsed = time.monotonic() - t0
        drive(core, 0.4)  # nothing more after giving up
        core.close()
        cmds = [r.msg for r in fake.commands]
    assert not req.success and "never answered" in req.message
    assert len(cmds) == 1 + CFG.max_retries
    assert [c.confirmation for c in cmds] == list(range(1 + CFG.max_retries))
    assert all(c.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and c.param1 == 1 for c in cmds)
    # not before the last retry's timeout; the upper bound only says it does give up (a loaded
    # machine can delay this test's loop, so it is loose)
    budget_s = (1 + CFG.max_retries) * CFG.ack_timeout_s
    assert budget_s - 0.02 <= elapsed < budget_s + 0.5, elapsed


def test_denied_command_fails_at_once_with_the_result_name():
    with FakePx4(ack_policy="deny") as fake:
        core = make_core(f"udpout:{fake.address}")
        assert drive(core, 3.0, until=lambda: core.status(time.monotonic()).link == LINK_OK)
        req = core.request_arm(True, time.monotonic())
        assert drive(core, 1.0, until=lambda: req.done)
        core.close()
        assert not req.success and "DENIED" in req.message
        assert len(fake.commands) == 1


def _refusal_catalog():
    from fpr_mavlink_bridge.fake_px4 import REFUSAL_EVENT_ID, REFUSAL_EVENT_TEXT
    from fpr_mavlink_bridge.px4_events import EventCatalog

    sub = str(REFUSAL_EVENT_ID & 0xFFFFFF)
    events = {sub: {"name": "check_armable_configuration", "message": REFUSAL_EVENT_TEXT}}
    doc = {"components": {"1": {"namespace": "px4", "event_groups": {"arming_check": {}}}}}
    doc["components"]["1"]["event_groups"]["arming_check"]["events"] = events
    return EventCatalog(doc)


def test_temporarily_rejected_arm_answers_once_with_px4s_reason():
    """PX4 refuses an arm with TEMPORARILY_REJECTED and says why only in EVENTs (issue 27,
    item 3): one attempt, no 'no COMMAND_ACK' retries, the reason in the answer and status."""
    from fpr_mavlink_bridge.fake_px4 import REFUSAL_EVENT_TEXT

    with FakePx4(ack_policy="temporarily_rejected") as fake:
        core = make_core(f"udpout:{fake.address}")
        core.events = _refusal_catalog()
        assert drive(core, 3.0, until=lambda: core.status(time.monotonic()).link == LINK_OK)
        core.drain_events()
        t0 = time.monotonic()
        req = core.request_arm(True, t0)
        assert drive(core, 2.0, until=lambda: req.done)
        took = time.monotonic() - t0
        events = core.drain_events()
        st = core.status(time.monotonic())
        core.close()
        arms = [r for r in fake.commands if r.msg.command == 400]
    assert not req.success and "TEMPORARILY_REJECTED" in req.message
    assert REFUSAL_EVENT_TEXT in req.message, req.message
    assert len(arms) == 1 and took < 0.3 + 0.2
    assert not any("no COMMAND_ACK" in t for _, t in events)
    assert ("error", f"PX4: {REFUSAL_EVENT_TEXT}") in events
    assert st.autopilot_message == f"arm refused: {REFUSAL_EVENT_TEXT}"


def test_packet_loss_counts_the_autopilots_own_sequence_only():
    """Unknown message ids still advance the sequence, a late packet is no loss, a stranger's
    packets do not count (issue 27 item 4, issue 26 item 6)."""
    from fpr_mavlink_bridge.px4_events import encode_event

    with FakePx4(send_telemetry=False) as fake:
        core = make_core(f"udpout:{fake.address}")
        assert drive(core, 3.0, until=lambda: core.status(time.monotonic()).link == LINK_OK)
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        target = fake.peer_addr
        for i in range(60):
            fake.send_event(0x01000001, 6)  # unknown to the dialect: must not look lost
            fake.send_heartbeat_now()
            # a foreign sender with its own sequence (jumps every packet)
            stranger.sendto(encode_event((i * 37) % 256, 9, 9, 1, 0, i, 6), target)
            time.sleep(0.002)
        # a pair out of order: seq n+1 then n
        seq = fake.mav.seq
        late = encode_event(seq, 1, 1, 0x01000001, 0, 900, 6)
        early = encode_event((seq + 1) % 256, 1, 1, 0x01000001, 0, 901, 6)
        fake.mav.seq = (seq + 2) % 256
        fake.sock.sendto(early, target)
        fake.sock.sendto(late, target)
        drive(core, 0.5)
        st = core.status(time.monotonic())
        received, lost = core.ap_received, core.ap_lost
        core.close()
        stranger.close()
    assert received >= 120 and lost == 0, (received, lost)
    assert st.packet_loss_percent == 0.0


def test_arm_refused_while_autopilot_unheard():
    port = free_udp_port()  # nobody listens there
    core = make_core(f"udpout:127.0.0.1:{port}")
    drive(core, 0.2, cmd=CMD)
    req = core.request_arm(True, time.monotonic())
    st = core.status(time.monotonic())
    core.close()
    assert req.done and not req.success and "HEARTBEAT" in req.message
    assert st.link == LINK_LOST and st.flight_mode == "NO_HEARTBEAT"
    assert math.isinf(st.heartbeat_age_s)


def _heartbeat_frame(seq=0):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.seq = seq
    msg = mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 1, 3 << 16, 3)
    return bytes(msg.pack(mav))


def test_garbage_and_truncated_frames_do_not_crash_the_relay():
    rng = random.Random(1234)
    with FakePx4(send_telemetry=False) as fake:
        core = make_core(f"udpout:{fake.address}")
        assert drive(core, 3.0, cmd=CMD, until=lambda: fake.peer_addr is not None)
        relay_addr = fake.peer_addr
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        frame = _heartbeat_frame()
        payloads = []
        for i in range(300):
            kind = i % 4
            if kind == 0:
                payloads.append(bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))))
            elif kind == 1:
                payloads.append(frame[: rng.randint(1, len(frame) - 1)])  # truncated frame
            elif kind == 2:
                # valid prefix and a huge length, then noise: looks like the start of a frame
                payloads.append(
                    bytes([0xFD, 0xFF, 0, 0]) + bytes(rng.getrandbits(8) for _ in range(20))
                )
            else:
                bad = bytearray(frame)
                bad[rng.randrange(len(bad))] ^= 0xFF  # bit flip: bad CRC
                payloads.append(bytes(bad))
        for p in payloads:
            attacker.sendto(p, relay_addr)
        drive(core, 0.3, cmd=CMD)
        before = core.link.messages_received
        # a truncated frame followed by a valid heartbeat: the heartbeat must still get through
        attacker.sendto(frame[:7], relay_addr)
        attacker.sendto(_heartbeat_frame(seq=200), relay_addr)
        drive(core, 0.3, cmd=CMD)
        attacker.close()
        st = core.status(time.monotonic())
        n_sp = len(fake.messages("SET_ATTITUDE_TARGET"))
        core.close()
    assert st.bad_data_count > 50, st
    assert st.truncated_frame_count > 50, st
    assert core.link.messages_received > before
    assert st.streaming and n_sp > 50
    assert st.flight_mode == "POSCTL"  # learnt from the valid heartbeat behind the garbage


def test_wrong_signing_key_is_rejected_and_counted():
    key, wrong = bytes(range(32)), bytes(range(1, 33))
    with FakePx4(signing_key=wrong) as fake:
        core = make_core(f"udpout:{fake.address}", key=key)
        drive(core, 1.8, cmd=CMD)
        st = core.status(time.monotonic())
        core.close()
    assert st.signature_rejected_count >= 3
    assert st.link == LINK_LOST and st.flight_mode == "NO_HEARTBEAT"

    with FakePx4(signing_key=None) as fake:  # unsigned autopilot: rejected too
        core = make_core(f"udpout:{fake.address}", key=key)
        drive(core, 1.2, cmd=CMD)
        st = core.status(time.monotonic())
        core.close()
    assert st.signature_rejected_count >= 3 and st.link == LINK_LOST


def test_right_signing_key_links_and_signs_outgoing():
    key = bytes(range(32))
    with FakePx4(signing_key=key) as fake:
        core = make_core(f"udpout:{fake.address}", key=key)
        assert drive(
            core, 3.0, cmd=CMD, until=lambda: core.status(time.monotonic()).link == LINK_OK
        )
        st = core.status(time.monotonic())
        sps = fake.messages("SET_ATTITUDE_TARGET")
        core.close()
    assert st.signature_rejected_count == 0
    assert sps and all(r.msg.get_signed() for r in sps)


def test_udpin_relay_talks_once_the_autopilot_speaks_first():
    # PX4 SITL style: the autopilot sends to the relay's port (udpin side).
    port = free_udp_port()
    core = make_core(f"udpin:127.0.0.1:{port}")
    with FakePx4(peer_addr=("127.0.0.1", port)) as fake:
        fake.q_ned_frd_wxyz = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(Q_TILTED)
        ok = drive(core, 3.0, cmd=CMD, until=lambda: len(fake.messages("SET_ATTITUDE_TARGET")) > 20)
        drive(core, 0.3, cmd=CMD)
        st = core.status(time.monotonic())
        core.close()
    assert ok
    assert st.link == LINK_OK and st.battery_voltage_v == pytest.approx(12.3)
    assert st.battery_remaining == pytest.approx(0.76)
    np.testing.assert_allclose(
        frames.quat_canonical_xyzw(st.q_enu_flu_xyzw),
        frames.quat_canonical_xyzw(Q_TILTED),
        atol=1e-6,
    )
    assert st.packet_loss_percent == pytest.approx(0.0, abs=1.0)


@pytest.mark.parametrize(("policy", "ready"), [("accept", True), ("temporarily_rejected", False)])
def test_ready_to_arm_is_px4s_pre_arm_health_bit_of_sys_status(policy, ready):
    """DroneStatus.ready_to_arm: SYS_STATUS health MAV_SYS_STATUS_PREARM_CHECK, which PX4 sets
    when it would arm now (the director arms no drone before every one has it)."""
    with FakePx4(ack_policy=policy) as fake:
        core = make_core(f"udpout:{fake.address}")
        assert not core.status(time.monotonic()).ready_to_arm  # before any SYS_STATUS
        assert drive(core, 3.0, until=lambda: core.status(time.monotonic()).link == LINK_OK)
        drive(core, 0.5)  # SYS_STATUS comes at 10 Hz with the attitude: a few of them
        st = core.status(time.monotonic())
        core.close()
    assert st.ready_to_arm is ready


def _lockstep_clock(rate: float = 0.3, start_s: float = 7.0):
    """A simulated clock [ns] running `rate` x the wall clock, as /clock in a lockstep flight."""
    t0 = time.monotonic()
    return lambda: int((start_s + rate * (time.monotonic() - t0)) * 1e9)


@pytest.mark.parametrize("relay_on_sim_clock", [True, False])
def test_timesync_on_the_simulated_clock_keeps_px4s_offset_still(relay_on_sim_clock):
    """PX4 SITL in lockstep runs on the simulator's time, as the MOCAP frames the relay forwards
    as vision are stamped. With the relay's clock = that time (timesync_clock "sim": the node
    gives /clock), both offsets stay put and PX4's filter (Timesync.cpp: 100 ms deviation
    limit) can converge; on the system clock, PX4's offset runs away by the simulator's
    slowness (0.7 s per wall second here)."""
    sim_ns = _lockstep_clock()
    px4_offset_ns = 2_000_000_000  # PX4's clock = simulated time + this
    with FakePx4() as fake:
        fake.clock_ns = lambda: sim_ns() + px4_offset_ns
        core = make_core(f"udpout:{fake.address}")
        if relay_on_sim_clock:
            core.clock_ns = sim_ns
        assert drive(core, 3.0, until=lambda: core.status(time.monotonic()).link == LINK_OK)
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:  # PX4's requests, 10 Hz as PX4 sends them
            fake.request_timesync()
            drive(core, 0.1)
        relay_offset_ns = core.timesync.offset_ns if core.timesync.synced else None
        core.close()
        answers = list(fake.timesync_answers)
    # PX4's sample (Timesync::update): offset = (ts1 + now) / 2 - tc1, in its clock, used only
    # when its round trip now - ts1 is below 10 ms (MAX_RTT_SAMPLE): within 5 ms of the truth
    good = [(ts1, tc1, now) for ts1, tc1, now in answers if now - ts1 < 10_000_000]
    offsets_ms = [((ts1 + now) / 2 - tc1) / 1e6 for ts1, tc1, now in good]
    assert len(offsets_ms) >= 3, answers  # loaded machine: some round trips are longer
    spread_ms = max(offsets_ms) - min(offsets_ms)
    if relay_on_sim_clock:
        assert all(tc1 > 0 for _, tc1, _ in answers)
        assert spread_ms < 10.0, offsets_ms
        assert abs(offsets_ms[-1] - px4_offset_ns / 1e6) < 5.0, offsets_ms
        assert relay_offset_ns == pytest.approx(px4_offset_ns, abs=10e6)
    else:
        assert spread_ms > 500.0, offsets_ms  # beyond PX4's 100 ms deviation limit


def test_timesync_waits_for_a_simulated_clock_not_heard_yet():
    """No /clock yet (clock_ns 0): the relay neither sends nor answers TIMESYNC, rather than a
    zero time (PX4 drops tc1 <= 0) that would seed the offset filters with nonsense."""
    with FakePx4() as fake:
        core = make_core(f"udpout:{fake.address}")
        core.clock_ns = lambda: 0
        assert drive(core, 3.0, until=lambda: core.status(time.monotonic()).link == LINK_OK)
        fake.request_timesync()
        drive(core, 1.2)
        core.close()
        sent = fake.messages("TIMESYNC")
    assert not sent and not fake.timesync_answers and not core.timesync.synced


def test_setpoint_time_source_command_stamp_puts_the_stamp_on_the_wire():
    """For the lockstep simulation: time_boot_ms carries the command's stamp (sim time), so the
    emulated autopilot knows which control period a set-point answers; re-sends keep it."""
    cfg = replace(CFG, setpoint_time_source="command_stamp")
    with FakePx4() as fake:
        core = make_core(f"udpout:{fake.address}", cfg=cfg)
        for k in range(20):
            now = time.monotonic()
            core.on_command(replace(CMD, stamp_s=12.345 + 0.005 * k), now)
            core.tick(now)
            time.sleep(0.004)
        drive(core, 0.05)  # re-sends of the last command only
        core.close()
        stamps = [r.msg.time_boot_ms for r in fake.messages("SET_ATTITUDE_TARGET")]
    assert stamps, "no set-point reached the autopilot"
    assert stamps[0] == 12345
    assert max(stamps) == 12345 + 5 * 19
    assert stamps == sorted(stamps)  # never an older stamp after a newer one
    with pytest.raises(ConfigError, match="setpoint_time_source"):
        replace(CFG, setpoint_time_source="gps").validate()


def _health_status(**kw):
    """A RelayStatus of a healthy, linked, streaming relay, with kw set."""
    import dataclasses

    from fpr_mavlink_bridge.relay_core import RelayStatus

    zero = {"bool": False, "int": 0, "float": 0.0, "str": ""}
    values = {f.name: zero.get(f.type, ()) for f in dataclasses.fields(RelayStatus) if f.init}
    values.update(
        link=LINK_OK, streaming=True, offboard_active=True, flight_mode="OFFBOARD", armed=True
    )
    values.update(kw)
    return RelayStatus(**values)


def test_relay_health_levels_and_messages():
    from fpr_mavlink_bridge.relay_core import LINK_DEGRADED, LINK_LOST, relay_health

    assert relay_health(_health_status(), True) == ("ok", "streaming")
    lost = relay_health(
        _health_status(link=LINK_LOST, streaming=False, watchdog_trip_count=2), True
    )
    assert lost.level == "error"
    assert lost.message == "autopilot link lost; watchdog: no fresh command, set-points stopped"
    waiting = relay_health(_health_status(streaming=False, link=LINK_DEGRADED), True)
    assert waiting == ("warn", "autopilot link degraded; waiting for commands")
    # a commanded AUTO.LAND flies without set-points: not an error, and said so
    landing = _health_status(
        streaming=False,
        watchdog_trip_count=1,
        offboard_active=False,
        landing_commanded=True,
        flight_mode="AUTO.LAND",
    )
    assert relay_health(landing, True) == ("ok", "landing (AUTO.LAND, commanded)")
    # ... but while PX4 still reports OFFBOARD the stream it flies on has stopped
    still = _health_status(streaming=False, watchdog_trip_count=1, landing_commanded=True)
    assert relay_health(still, True).level == "error"
    # landed and disarmed, PX4 back in OFFBOARD (as PX4 SITL does): the flight's end, no error
    landed = _health_status(streaming=False, watchdog_trip_count=1, armed=False)
    assert relay_health(landed, True) == ("ok", "idle (disarmed)")
    # inactive: nothing expected from it
    assert relay_health(_health_status(streaming=False), False) == ("ok", "idle (not active)")
    bad = relay_health(_health_status(rejected_command_count=3, signature_rejected_count=1), True)
    assert bad == ("warn", "3 commands rejected; 1 packets with bad signature")


def _gcs_heartbeat(mav) -> bytes:
    return mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(
        mav
    )


def test_fake_px4_one_peer_owns_the_link():
    """The emulated PX4's single-peer rule in the tests' stand-in: a second address is dropped
    and counted while the owner speaks, and takes the link over after OWNER_SILENT_S."""
    from fpr_mavlink_bridge import fake_px4

    owner, other = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    owner.bind(("127.0.0.1", 0))
    other.bind(("127.0.0.1", 0))
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    with FakePx4() as fake:
        dst = ("127.0.0.1", fake.port)
        owner.sendto(_gcs_heartbeat(mav), dst)
        assert fake.wait_for(lambda: len(fake.messages("HEARTBEAT")) == 1, 2.0)
        for _ in range(5):
            other.sendto(_gcs_heartbeat(mav), dst)
        assert fake.wait_for(lambda: fake.foreign_datagrams == 5, 2.0), fake.foreign_datagrams
        assert len(fake.messages("HEARTBEAT")) == 1
        assert fake.peer_addr == owner.getsockname()
        # the owner gone silent (a restarted relay, from a new port): the next sender owns it
        fake._peer_heard_t -= fake_px4.OWNER_SILENT_S
        other.sendto(_gcs_heartbeat(mav), dst)
        assert fake.wait_for(lambda: len(fake.messages("HEARTBEAT")) == 2, 2.0)
        assert fake.peer_addr == other.getsockname()
    owner.close()
    other.close()


def test_fake_px4_with_a_key_drops_unsigned_and_wrongly_signed_frames():
    key = bytes(range(32))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    unsigned = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    wrong = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    wrong.signing.secret_key, wrong.signing.sign_outgoing = bytes(32), True
    right = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    right.signing.secret_key, right.signing.sign_outgoing = key, True
    right.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    with FakePx4(signing_key=key) as fake:
        dst = ("127.0.0.1", fake.port)
        sock.sendto(_gcs_heartbeat(unsigned), dst)
        sock.sendto(_gcs_heartbeat(wrong), dst)
        assert fake.wait_for(lambda: len(fake.bad_data) == 2, 2.0), fake.bad_data
        sock.sendto(_gcs_heartbeat(right), dst)
        assert fake.wait_for(lambda: len(fake.messages("HEARTBEAT")) == 1, 2.0)
        assert len(fake.bad_data) == 2
    sock.close()


def test_a_signed_event_passes_a_signed_link_and_a_wrong_key_does_not():
    """The emulated PX4 signs its EVENTs on a signed link (pymavlink's packer cannot: EVENT is
    not in the pinned dialect), so a refusal's reason still reaches a signing relay."""
    from fpr_mavlink_bridge.px4_events import MSG_ID_EVENT, encode_event, frame_header

    key = bytes(range(32))
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    tx.signing.secret_key, tx.signing.link_id = key, 1
    tx.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    frames = [
        encode_event(i, 1, 1, 0x0102089D, 1000 + i, i, 2, signing=tx.signing) for i in range(3)
    ]
    unsigned = encode_event(9, 1, 1, 0x0102089D, 2000, 9, 2)
    for k, expect in ((key, 3), (bytes(32), 0)):
        # the relay's link on a signed connection (pymavlink itself checks no signature on a
        # message outside its dialect: every frame here parses)
        link = MavlinkLink("udpout:127.0.0.1:9", 255, 191, signing_key=k)
        mav = link.conn.mav
        mav.robust_parsing = True
        got = [m for f in [*frames, unsigned] for m in (mav.parse_buffer(f) or [])]
        assert len(got) == 4 and all(m.get_msgId() < 0 for m in got)
        events = [m for m in got if link.signed_if_signing(m)]
        link.close()
        assert len(events) == expect, k
        assert all(frame_header(m.get_msgbuf())[3] == MSG_ID_EVENT for m in events)
        assert link.signature_rejected_count == 4 - expect
