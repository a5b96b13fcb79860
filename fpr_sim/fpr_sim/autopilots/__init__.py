"""Autopilot variation point of fpr_sim: what turns each drone's set-points into motor thrusts.

One interface, :class:`AutopilotBackend`, two backends (graph variable ``autopilot``):

- ``emulated`` (:mod:`fpr_sim.autopilots.emulated`, the default): our emulation of PX4's inner
  loops and offboard state machine in Python (fpr_sim.autopilot), served to the relays by
  fpr_sim.mavlink_endpoint.
- ``px4_sitl`` (:mod:`fpr_sim.autopilots.px4_sitl`): one real PX4 SITL process per drone in
  lockstep with MuJoCo through PX4's simulator_mavlink (HIL_SENSOR in, HIL_ACTUATOR_CONTROLS
  out); the relays talk to PX4's own offboard port.

A backend acts at every inner-loop tick (``inner_tick``: set the drone's four rotor actuators,
MuJoCo ctrl [N]) and, while the robot is held on its stand, at the same ticks without physics
(``stand_tick``). The simulator asks it whether each drone is armed and flying (the stand lets go
when all are) and for its mode's name (ground truth).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from fpr_sim.core import Simulator

#: the values of the graph variable / sim_node parameter `autopilot`
BACKENDS = ("emulated", "px4_sitl")


class AutopilotBackend(Protocol):
    """What the simulator needs of the drones' autopilots (all times simulated seconds)."""

    name: str

    def reset(self, sim: Simulator) -> None:
        """The simulator was reset (t = 0)."""

    def inner_tick(self, sim: Simulator) -> None:
        """One inner-loop tick at sim.time_s, between mj_step1 and mj_step2: write every drone's
        rotor commands [N] to sim.data.ctrl[sim.layout.motor_actuators[i]]."""

    def stand_tick(self, sim: Simulator) -> None:
        """The same tick while the stand holds the robot (no physics: the drones at rest)."""

    def armed(self, i: int) -> bool: ...

    def flying(self, i: int) -> bool:
        """Armed and taking the offboard set-points (the stand lets go when every drone is)."""

    def mode_name(self, i: int) -> str: ...

    def close(self) -> None:
        """Stop whatever the backend started (processes, sockets)."""
