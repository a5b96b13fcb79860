"""PX4 command transactions (COMMAND_LONG / COMMAND_ACK): arming and mode requests."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field

# pymavlink picks MAVLink 1 or 2 when first imported; this relay speaks MAVLink 2 only.
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from fpr_mavlink_bridge import px4  # noqa: E402
from fpr_mavlink_bridge.relay_status import LINK_LOST  # noqa: E402

mavlink = mavutil.mavlink

#: how long a refused request waits for PX4's EVENTs saying why [s] (they came within 10 ms of
#: the COMMAND_ACK on PX4 SITL)
REASON_WAIT_S = 0.3

_RESULT_NAMES = {
    getattr(mavlink, n): n[len("MAV_RESULT_") :]
    for n in dir(mavlink)
    if n.startswith("MAV_RESULT_") and n != "MAV_RESULT_ENUM_END"
}


# --- command transactions (COMMAND_LONG / COMMAND_ACK) -----------------------------------------
@dataclass
class CommandRequest:
    """One COMMAND_LONG exchange with bounded retries; `done`, `success`, `message`: the result."""

    name: str
    command: int
    params: tuple[float, float, float, float, float, float, float]
    attempts: int = 0
    last_sent_s: float = -math.inf
    done: bool = False
    success: bool = False
    message: str = ""
    result: int | None = None
    callbacks: list[Callable[[CommandRequest], None]] = field(default_factory=list)

    def add_done_callback(self, cb: Callable[[CommandRequest], None]) -> None:
        """Call cb(request) when done (at once if it already is)."""
        if self.done:
            cb(self)
        else:
            self.callbacks.append(cb)

    def finish(self, success: bool, message: str, result: int | None = None) -> None:
        if self.done:
            return
        self.done, self.success, self.message, self.result = True, success, message, result
        for cb in self.callbacks:
            cb(self)
        self.callbacks.clear()


class CommandTransactions:
    """RelayCore's arming and mode requests and their COMMAND_ACK handling (a mixin)."""

    def request_arm(self, arm: bool, now: float) -> CommandRequest:
        """MAV_CMD_COMPONENT_ARM_DISARM with ACK check and bounded retries."""
        name = "arm" if arm else "disarm"
        req = CommandRequest(
            name,
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0 if arm else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        )
        # Disarming is always attempted; arming needs an autopilot that is there.
        if arm and self._link_state == LINK_LOST:
            req.finish(False, f"arm refused: {self._no_link_reason(now)}")
            self._record(req)
            return req
        return self._start(req, now)

    @staticmethod
    def _set_mode_request(name: str, main_mode: int, sub_mode: int = 0) -> CommandRequest:
        """MAV_CMD_DO_SET_MODE to a PX4 custom main / sub mode (px4_custom_mode.h)."""
        params = (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main_mode))
        return CommandRequest(
            name, mavlink.MAV_CMD_DO_SET_MODE, (*params, float(sub_mode), 0.0, 0.0, 0.0, 0.0)
        )

    def request_offboard(self, now: float) -> CommandRequest:
        """MAV_CMD_DO_SET_MODE to PX4 OFFBOARD (main mode 6), once set-points are streaming."""
        req = self._set_mode_request("offboard", px4.MAIN_MODE_OFFBOARD)
        self._landing_commanded = False  # a new flight phase: a stream lost now is an error
        self._update_streaming(now)
        streamed_s = now - self._stream_started_s if self._streaming else 0.0
        if self._link_state == LINK_LOST:
            req.finish(False, f"offboard refused: {self._no_link_reason(now)}")
        elif not self._streaming:
            req.finish(
                False,
                "offboard refused: no fresh command, so no set-point stream (PX4 rejects "
                "OFFBOARD without one); publish commands first",
            )
        elif streamed_s < self.cfg.offboard_min_stream_s:
            req.finish(
                False,
                f"offboard refused: set-points streamed for {streamed_s:.2f} s only, PX4 "
                f"needs > {self.cfg.offboard_min_stream_s} s (offboard_min_stream_s)",
            )
            # only early: the caller retries (the flight director does every 0.5 s), nothing
            # went wrong; as a WARN it stood in every flight's relay log
            self._record(req, level="info")
            return req
        if req.done:
            self._record(req)
            return req
        return self._start(req, now)

    def request_land(self, now: float) -> CommandRequest:
        """MAV_CMD_DO_SET_MODE to PX4 AUTO.LAND (main mode 4, sub mode 6): the autopilot lands
        on its own from now, instead of holding the last set-point until its offboard-loss
        failsafe (COM_OF_LOSS_T) when the set-points stop. Needs the link, as arming does."""
        req = self._set_mode_request("land", px4.MAIN_MODE_AUTO, px4.AUTO_SUB_MODE_LAND)
        if self._link_state == LINK_LOST:
            req.finish(False, f"land refused: {self._no_link_reason(now)}")
            self._record(req)
            return req
        req.add_done_callback(self._on_land_done)
        return self._start(req, now)

    def _on_land_done(self, req: CommandRequest) -> None:
        if req.success:
            self._landing_commanded = True

    def _no_link_reason(self, now: float) -> str:
        if self._hb_received_s == -math.inf:
            return "no HEARTBEAT ever received from the autopilot"
        return f"no autopilot HEARTBEAT for {self.heartbeat_age_s(now):.1f} s (link lost)"

    def _start(self, req: CommandRequest, now: float) -> CommandRequest:
        old = self._pending.pop(req.command, None)
        if old is not None:
            old.finish(False, f"{old.name}: superseded by a new {req.name} request")
            self._record(old)
        self._pending[req.command] = req
        self._send_command(req, now)
        return req

    def _send_command(self, req: CommandRequest, now: float) -> None:
        msg = self.link.conn.mav.command_long_encode(
            self.cfg.target_system,
            self.cfg.target_component,
            req.command,
            min(req.attempts, 255),  # confirmation: 0 first, +1 per retransmission
            *req.params,
        )
        req.attempts += 1
        req.last_sent_s = now
        self.link.send(msg)

    def _run_transactions(self, now: float) -> None:
        for command, req in list(self._pending.items()):
            if now - req.last_sent_s < self.cfg.ack_timeout_s:
                continue
            if req.attempts <= self.cfg.max_retries:
                self._event(
                    "warn",
                    f"{req.name}: no COMMAND_ACK after {self.cfg.ack_timeout_s} s, retry "
                    f"{req.attempts}/{self.cfg.max_retries}",
                )
                self._send_command(req, now)
            else:
                del self._pending[command]
                req.finish(
                    False,
                    f"{req.name}: autopilot never answered ({req.attempts} attempts, "
                    f"ack_timeout_s = {self.cfg.ack_timeout_s} s)",
                )
                self._record(req)

    def _handle_ack(self, msg, now: float) -> None:
        req = self._pending.get(int(msg.command))
        if req is None:
            return
        result = int(msg.result)
        name = _RESULT_NAMES.get(result, str(result))
        if result == mavlink.MAV_RESULT_ACCEPTED:
            del self._pending[req.command]
            req.finish(True, f"{req.name}: accepted by PX4", result)
        elif result == mavlink.MAV_RESULT_IN_PROGRESS:
            req.last_sent_s = now  # PX4 is working on it: wait another ack_timeout_s
            return
        elif result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
            # PX4 refuses with TEMPORARILY_REJECTED (an arming check failed) and says why in
            # EVENTs: re-sending cannot help. For an arm, ask PX4 to report its arming checks
            # (MAV_CMD_RUN_PREARM_CHECKS) and answer with the reasons that come.
            del self._pending[req.command]
            self._reasons = []
            if req.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.link.send(
                    self.link.conn.mav.command_long_encode(
                        self.cfg.target_system,
                        self.cfg.target_component,
                        mavlink.MAV_CMD_RUN_PREARM_CHECKS,
                        0,
                        *(0.0,) * 7,
                    )
                )
            self._awaiting_reason = (req, name, now + REASON_WAIT_S)
            return
        else:
            del self._pending[req.command]
            req.finish(False, f"{req.name}: PX4 answered {name}", result)
        self._record(req)

    def _finish_refusal(self, now: float) -> None:
        """End a refused request with PX4's reasons once they had REASON_WAIT_S to come."""
        if self._awaiting_reason is None or now < self._awaiting_reason[2]:
            return
        req, result_name, _ = self._awaiting_reason
        self._awaiting_reason = None
        why = "; ".join(dict.fromkeys(self._reasons)) or "PX4 gave no reason"
        self.autopilot_message = f"{req.name} refused: {why}"  # the reasons, not just the last
        req.finish(False, f"{req.name}: PX4 answered {result_name}: {why}")
        self._record(req)

    def _record(self, req: CommandRequest, level: str | None = None) -> None:
        """Keep the request's result; logged as info, or error when refused (unless `level`)."""
        self.last_command_result = req.message
        self._event(level or ("info" if req.success else "error"), req.message)
