"""The relay over a serial line (issue 30): a pseudo-terminal behind a stable name, a stand-in
PX4 on its far end. A lost device (the adapter unplugged) is reported at once (not streaming,
link LOST, no set-point counted as sent), reopened with back-off, and the stream resumes when
the autopilot answers on the device that came back."""

from __future__ import annotations

import math
import time
from pathlib import Path

from fpr_mavlink_bridge.fake_px4 import FakePx4
from fpr_mavlink_bridge.relay_core import (
    LINK_LOST,
    LINK_OK,
    SERIAL_REOPEN_MAX_S,
    Command,
    MavlinkLink,
    RelayConfig,
    RelayCore,
)
from fpr_mavlink_bridge.thrust_curve import load_thrust_curve
from tests.helpers.pty_link import PtySerialBridge

CURVE = Path(__file__).resolve().parents[1] / "config" / "params" / "thrust_curve.yaml"
HOVER_Q_XYZW = (0.0, 0.0, 0.0, 1.0)


def _run(core, until, timeout_s, period_s=0.005):
    """Drive the core as the node does (a command and a tick every period) until until(status)
    holds; return (status, seconds waited). Every status on the way goes to `seen`."""
    t0 = time.monotonic()
    seen = []
    while True:
        now = time.monotonic()
        core.on_command(Command(0, "drone1", 5.0, HOVER_Q_XYZW, 0, now), now)
        core.tick(now)
        st = core.status(now)
        seen.append(st)
        if until(st) or now - t0 > timeout_s:
            return st, now - t0, seen
        time.sleep(period_s)


def test_lost_serial_device_is_reported_reopened_and_streaming_resumes(tmp_path):
    with FakePx4() as fake, PtySerialBridge(fake.address, tmp_path / "ttyPX4") as line:
        link = MavlinkLink(line.connection, 1, 191)
        assert link.is_serial
        core = RelayCore(RelayConfig(), load_thrust_curve(CURVE), link, time.monotonic())
        core.set_streaming_enabled(True, time.monotonic())
        st, _, _ = _run(core, lambda s: s.link == LINK_OK and s.streaming, 10.0)
        assert st.link == LINK_OK and st.streaming, st
        assert fake.wait_for(lambda: fake.messages("SET_ATTITUDE_TARGET"), 5.0)

        line.unplug()
        st, lost_after_s, _ = _run(core, lambda s: s.device_lost, 5.0)
        assert st.device_lost and not st.streaming and st.link == LINK_LOST, st
        sent_at_loss, io_errors_at_loss = st.setpoints_sent, st.io_error_count
        # away for a while: no set-point counted, no error storm, reopen tried with back-off
        st, _, seen = _run(core, lambda s: False, 1.5)
        assert all(s.device_lost and not s.streaming and s.link == LINK_LOST for s in seen)
        assert st.setpoints_sent == sent_at_loss
        assert st.io_error_count == io_errors_at_loss
        # delays 0.1, 0.2, 0.4, 0.8 s...: at most ~4 attempts in 1.5 s, at least 2
        assert 2 <= link.reopen_attempt_count <= 5, link.reopen_attempt_count
        assert "reopen of" in link.last_io_error, link.last_io_error

        line.plug()
        n_before = len(fake.messages("SET_ATTITUDE_TARGET"))
        # the next reopen comes within SERIAL_REOPEN_MAX_S, FakePx4's HEARTBEAT within 1 s
        st, resumed_after_s, _ = _run(core, lambda s: s.streaming, SERIAL_REOPEN_MAX_S + 5.0)
        assert st.streaming and not st.device_lost, st
        # the frames lost while unplugged count as packet loss: DEGRADED until they age out
        st, ok_after_s, _ = _run(core, lambda s: s.link == LINK_OK, 10.0)
        assert st.link == LINK_OK and st.streaming, st
        assert st.device_reopen_count == 1
        assert st.setpoints_sent > sent_at_loss
        assert fake.wait_for(
            lambda: len(fake.messages("SET_ATTITUDE_TARGET")) > n_before + 10, 5.0
        ), "no set-points reached the autopilot after the device came back"
        assert math.isfinite(lost_after_s) and math.isfinite(resumed_after_s)
        print(
            f"loss seen after {lost_after_s:.3f} s; after the device came back: streaming "
            f"again in {resumed_after_s:.3f} s, link OK {ok_after_s:.3f} s later"
        )
        core.close()
