"""The emulated PX4 behind the autopilot interface: per drone, fpr_sim.autopilot's offboard state
machine (sim.px4[i]) and inner loop (sim.autopilots[i]), as the simulator has always run them.
The relays reach them through fpr_sim.mavlink_endpoint (command_source mavlink)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from fpr_sim.autopilot import Setpoint

if TYPE_CHECKING:
    from fpr_sim.core import Simulator


class EmulatedBackend:
    """The state machines and inner loops live on the simulator (sim.px4, sim.autopilots: tests
    and the MAVLink endpoints use them directly); this backend runs them at each tick."""

    name = "emulated"

    def __init__(self) -> None:
        self._sim: Simulator | None = None

    def reset(self, sim: Simulator) -> None:
        self._sim = sim

    def inner_tick(self, sim: Simulator) -> None:
        d, lay = sim.data, sim.layout
        dt = sim.cfg.inner_loop_period_s
        t = sim.time_s
        idle = sim.cfg.gains.idle_thrust_normalized
        ctrl = d.ctrl
        # Python floats from here: arithmetic on numpy scalars is several times slower
        xq, xm, cv = d.xquat.tolist(), d.xmat.tolist(), d.cvel.tolist()
        xipos = d.xipos
        for i in range(sim.n):
            px = sim.px4[i]
            px.observe_height(t, float(xipos[lay.drone_bodies[i], 2]))
            sp = px.update(t)
            sim.active[i] = sp
            acts = lay.motor_actuators[i]
            if sp is None:
                for a in acts:
                    ctrl[a] = 0.0
                sim.autopilots[i].reset()
                sim._land_z.pop(i, None)  # disarmed: a later landing starts its speed afresh
                continue
            if px.landing:
                # the land failsafe descends on the drone's vertical speed (its EKF's, here the
                # CoM's height differenced over the inner-loop period)
                z = float(d.xipos[lay.drone_bodies[i], 2])
                z0 = sim._land_z.get(i)
                sim._land_z[i] = z
                if z0 is not None:
                    sp = Setpoint(
                        px.land_thrust(sp.thrust_normalized, (z - z0) / dt), sp.attitude_xyzw
                    )
            if sp.thrust_normalized < idle:
                sp = Setpoint(idle, sp.attitude_xyzw, sp.body_rates_flu)
            b = lay.drone_bodies[i]
            qw, qx, qy, qz = xq[b]
            r = xm[b]
            w0, w1, w2 = cv[b][0:3]  # angular velocity (world) at the CoM
            om = (
                r[0] * w0 + r[3] * w1 + r[6] * w2,
                r[1] * w0 + r[4] * w1 + r[7] * w2,
                r[2] * w0 + r[5] * w1 + r[8] * w2,
            )
            q_est = px.estimated_q_enu_flu_xyzw((qx, qy, qz, qw))  # its EKF's heading
            ctrl[acts] = sim.autopilots[i].update(sp, q_est, om, dt)

    def stand_tick(self, sim: Simulator) -> None:
        for i in range(sim.n):
            z = float(sim.data.xipos[sim.layout.drone_bodies[i], 2])
            sim.px4[i].observe_height(sim.time_s, z)  # its land detector
            sim.active[i] = sim.px4[i].update(sim.time_s)

    def armed(self, i: int) -> bool:
        return self._sim.px4[i].armed

    def flying(self, i: int) -> bool:
        s = self._sim.px4[i]
        return s.armed and s.offboard

    def mode_name(self, i: int) -> str:
        return self._sim.px4[i].mode_name

    def close(self) -> None:
        pass
