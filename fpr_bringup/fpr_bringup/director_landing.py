"""The flight director's landing paths and touchdown watch (fpr_bringup.flight_sequence's
module docstring, abort steps a and b), as a part of the `fpr_director` node
(fpr_bringup.director_node.Director inherits it; it uses the node's state, parameters and
service calls)."""

from __future__ import annotations

import math
import time

from std_srvs.srv import Trigger

from fpr_bringup.flight_rules import FlightError, Phase
from fpr_bringup.touchdown import TouchdownDetector, mean_offset_m
from fpr_msgs.msg import ControllerDiagnostics, State

#: simulated time standing still this long [s, wall]: the simulator is gone
CLOCK_STOPPED_S = 5.0


class Landing:
    """Mixin of Director: land, then wait for the touchdown."""

    def _wait_sim(self, what: str, pred, sim_s: float, wall_s: float) -> bool:
        """Wait for `pred` at most sim_s of simulated time and wall_s of wall time."""
        t0 = self.sim_time()
        end = time.monotonic() + wall_s
        while not pred():
            if self.sim_time() > t0 + sim_s or time.monotonic() > end:
                self.say(f"warning: {what}: not reached, going on")
                return False
            time.sleep(0.02)
        return True

    def land(self, targets: tuple[str, ...]) -> None:
        """Abort path, before disarming: land first (module docstring, steps a and b); targets:
        the relays whose drone may be in the air (the sequence's Request.drones)."""
        self.phase = Phase.LANDING
        ctrl = self.get_parameter("controller_node").value
        with self.lock:
            diag = self.diag
            alive = time.monotonic() - self.diag_wall < float(
                self.get_parameter("part_timeout_s").value
            )
        if alive and diag is not None and diag.state == ControllerDiagnostics.STATE_DESCEND:
            self.say("landing: controller's controlled descent in progress, waiting for touchdown")

            def touched_down():
                with self.lock:
                    d = self.diag
                return d is not None and max(d.thrust_n, default=0.0) <= self.min_thrust_n + 1e-6

            if self._wait_sim(
                "touchdown", touched_down, float(self.get_parameter("landing_timeout_s").value), 120
            ):
                self.say("landing: touchdown (controller at minimum thrust)")
            return
        # every autopilot to AUTO.LAND now: left to its offboard-loss failsafe, each would fly
        # the last set-point for COM_OF_LOSS_T more (seen: 18 N on every drone after a link
        # loss, a climb from 1.3 to 3 m, then a fall at 3 m/s)
        landing = []
        for r in self.relays:
            if r.name not in targets:
                self.say(
                    f"landing: {r.name}: not asked (its drone disarmed, or its relay not there)"
                )
                continue
            try:
                res = self.call(Trigger, f"/{r.name}/land", Trigger.Request(), timeout=5.0)
                ok, why = res.success, res.message
            except FlightError as exc:
                ok, why = False, str(exc)
            if ok:
                landing.append(r.name)
            else:
                self.say(
                    f"landing: {r.name}: AUTO.LAND not confirmed ({why}): its failsafe lands it"
                )
        if landing:
            # the relays stop streaming once the controller is gone; when their autopilot has
            # reported leaving OFFBOARD by then (its next HEARTBEAT, <= 1 s), they know it is
            # landing as commanded, not falling back on its offboard-loss failsafe (otherwise
            # each relay logged that failsafe as an ERROR at the end of every flight)
            names = set(landing)

            def confirmed_left_offboard():
                return self._left_offboard(r for r in self.relays if r.name in names)

            self._wait_sim("AUTO.LAND reported by every autopilot", confirmed_left_offboard, 3.0, 5)
        self.say(
            f"landing: AUTO.LAND commanded to {landing or 'no drone'}; deactivating the "
            "controller: every relay stops streaming (a drone not landing yet lands on its "
            "offboard-loss failsafe)"
        )
        try:
            # short timeout: a crashed controller does not answer (and then streams nothing)
            if self.lifecycle_state(ctrl, timeout=5.0) == "active":
                self.transition(ctrl, "deactivate")
        except FlightError as exc:
            self.say(f"warning: {exc} (controller gone: nothing to stop)")

        def none_offboard():
            return self._left_offboard(self.relays)

        if self._wait_sim("every autopilot in its failsafe", none_offboard, 10.0, 120):
            self.say("landing: every autopilot left OFFBOARD (landing)")
        self.wait_touchdown()

    def _left_offboard(self, relays) -> bool:
        """Every one of these relays' autopilots reports not being in OFFBOARD. Only fresh
        statuses count: a drone whose relay is gone (no status for part_timeout_s) cannot be
        confirmed, its autopilot's failsafe acts alone (it gets no set-points either)."""
        t_out = float(self.get_parameter("part_timeout_s").value)
        now = time.monotonic()
        with self.lock:
            return all(
                now - self.status_wall.get(r.drone_index, -math.inf) > t_out
                or not self.status[r.drone_index].offboard_active
                for r in relays
            )

    def _drone_positions(self) -> dict[int, tuple[float, float, float]]:
        """Each relay's drone's own position estimate (DroneStatus.local_position_enu_m) [m],
        when its status and the estimate in it are fresh (part_timeout_s) and finite."""
        t_out = float(self.get_parameter("part_timeout_s").value)
        now = time.monotonic()
        out = {}
        with self.lock:
            for i, s in self.status.items():
                p = s.local_position_enu_m
                xyz = (float(p.x), float(p.y), float(p.z))
                if (
                    now - self.status_wall.get(i, -math.inf) <= t_out
                    and s.local_position_age_s <= t_out
                    and all(math.isfinite(c) for c in xyz)
                ):
                    out[i] = xyz
        return out

    def _fresh_state(self) -> State | None:
        """The newest state estimate, if it is recent (part_timeout_s wall) and not stale."""
        t_out = float(self.get_parameter("part_timeout_s").value)
        with self.lock:
            m, age = self.state, time.monotonic() - self.state_wall
        return m if m is not None and age <= t_out and not m.stale else None

    def _watch_state(self) -> bool:
        """Subscribe to the state estimate again (the subscription ended after the bring-up, for
        its cost) and wait for a fresh one; False when none comes (1 s simulated, 5 s wall)."""
        from fpr_bringup.director_node import STATE_READER_QOS

        with self.lock:
            self.state, self.state_wall = None, -math.inf
            self._state_needed = True
            if self._state_sub is None:
                self._state_sub = self.create_subscription(
                    State, "/fpr/state", self._on_state, STATE_READER_QOS
                )
        return self._wait_sim(
            "a fresh state estimate", lambda: self._fresh_state() is not None, 1.0, 5.0
        )

    def wait_touchdown(self) -> None:
        """Abort step b's end: until the estimated platform is at rest (module docstring)."""
        self.phase = Phase.TOUCHDOWN
        t0 = self.sim_time()
        got_one = self._watch_state()
        if not got_one and self._drones_touchdown(t0):
            return
        if not got_one:
            wait = float(self.get_parameter("landing_wait_s").value)
            end = time.monotonic() + 60.0
            ticked = (self.sim_time(), time.monotonic())  # the clock's last step
            while self.sim_time() < t0 + wait and time.monotonic() < end:
                if self.sim_time() != ticked[0]:
                    ticked = (self.sim_time(), time.monotonic())
                elif time.monotonic() - ticked[1] > CLOCK_STOPPED_S:
                    break  # the simulator is gone: its time does not pass, nothing to wait for
                time.sleep(0.02)
            self.say(
                f"landing: no fresh state estimate, touchdown not seen: waited "
                f"{self.sim_time() - t0:.1f} s (simulated, landing_wait_s)"
            )
            return
        detector = self._touchdown_detector(self.bringup_z_m)
        drones = self._touchdown_detector(0.0)  # offsets: the bring-up is at 0
        lost = [False]
        seen: list[tuple[int, int] | None] = [None]  # the stamp of the last estimate fed

        def at_rest() -> bool:
            m = self._fresh_state()
            if m is None:  # the estimate gone mid-landing: the drones' own, as without one
                lost[0] = True
                offset = mean_offset_m(self._drone_positions(), self.bringup_drone_m)
                return drones.update(self.sim_time(), offset)
            stamp = (m.header.stamp.sec, m.header.stamp.nanosec)
            if stamp == seen[0]:
                # no new estimate: the same one again would read as at rest (a dead estimator's
                # last state, still "fresh" for part_timeout_s: touchdown "seen" 0.7 m up)
                return False
            seen[0] = stamp
            p = m.platform.position  # world frame [m]
            return detector.update(self.sim_time(), (p.x, p.y, p.z))

        timeout = float(self.get_parameter("landing_timeout_s").value)
        if self._wait_sim("touchdown", at_rest, timeout, 120):
            m = self._fresh_state()
            z = f" at z = {m.platform.position.z:.2f} m" if m is not None else ""
            if lost[0]:
                z += "; the state estimate was lost: seen from the drones' own estimates"
            t = self.sim_time()
            self.say(
                f"landing: touchdown (platform at rest{z}) at t = {t:.3f} s, "
                f"{t - t0:.1f} s after the landing began (simulated)"
            )

    def _touchdown_detector(self, bringup_z_m: float) -> TouchdownDetector:
        """The touchdown test's parameters, no higher than touchdown_height_margin_m above
        `bringup_z_m` [m] (the platform's height, or 0 for the drones' offsets)."""
        margin = float(self.get_parameter("touchdown_height_margin_m").value)
        return TouchdownDetector(
            speed_max_m_s=float(self.get_parameter("touchdown_speed_m_s").value),
            hold_s=float(self.get_parameter("touchdown_hold_s").value),
            z_max_m=bringup_z_m + margin,
        )

    def _drones_touchdown(self, t0: float) -> bool:
        """No state estimate: the touchdown from the drones' own position estimates, each
        drone's offset from its bring-up position (fpr_bringup.touchdown.mean_offset_m), as
        the platform's would be seen. False when no drone reports one (then landing_wait_s)."""
        if mean_offset_m(self._drone_positions(), self.bringup_drone_m) is None:
            return False
        detector = self._touchdown_detector(0.0)  # offsets: the bring-up is at 0
        last: list[tuple[float, float, float] | None] = [None]

        def at_rest() -> bool:
            last[0] = mean_offset_m(self._drone_positions(), self.bringup_drone_m)
            return detector.update(self.sim_time(), last[0])

        timeout = float(self.get_parameter("landing_timeout_s").value)
        what = "touchdown from the drones' own position estimates (no state estimate)"
        if self._wait_sim(what, at_rest, timeout, 120):
            t = self.sim_time()
            dz = f" {last[0][2]:+.2f} m from their bring-up height," if last[0] else ""
            self.say(
                f"landing: touchdown (drones at rest,{dz} their autopilots' estimates; no state "
                f"estimate) at t = {t:.3f} s, {t - t0:.1f} s after the landing began (simulated)"
            )
        return True
