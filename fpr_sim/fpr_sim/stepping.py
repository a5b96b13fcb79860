"""The sim node's stepping loop: ROS callbacks, then as many periods as the clock mode allows,
then a sleep on the drones' UDP sockets or in the executor until something can happen."""

from __future__ import annotations

import math
import select
import time
from typing import TYPE_CHECKING

import rclpy

if TYPE_CHECKING:
    from fpr_sim.sim_node import SimNode


#: with MAVLink commands, how often the stepping loop serves ROS callbacks [s] (parameter services)
ROS_SPIN_PERIOD_S = 0.02


def spin(node: SimNode, executor, duration_wall_s: float | None = None, stop=None) -> None:
    """The stepping loop: handle callbacks, then advance the simulation (until `stop` is set,
    a threading.Event, when given).

    It sleeps while nothing can happen instead of polling: with MAVLink commands it blocks in
    select() on the drones' UDP sockets (at most `IDLE_WAIT_S`, so ROS services still run), with
    ROS commands in the executor's wait. A polling simulator took most of a CPU from the nodes
    whose answers it was waiting for (2-core machine, 9 processes)."""
    end = None if duration_wall_s is None else time.monotonic() + duration_wall_s
    socks = [ep.conn.port for ep in node.endpoints]
    drain = 1 if socks else 4  # ROS commands (direct mode) arrive as callbacks: take them all
    next_spin = -math.inf
    while (
        rclpy.ok(context=executor.context)
        and (end is None or time.monotonic() < end)
        and (stop is None or not stop.is_set())
    ):
        now = time.monotonic()
        if not socks or now >= next_spin:
            # with MAVLink commands, ROS brings only parameter requests: serving them every
            # ROS_SPIN_PERIOD_S keeps the executor (~0.1-0.3 ms a call, even idle) off the
            # path from a set-point's arrival to the step it releases
            next_spin = now + ROS_SPIN_PERIOD_S
            for _ in range(drain):
                executor.spin_once(timeout_sec=0.0)
        if node.tick():
            continue
        wait = node.idle_wait_s()
        if socks:
            select.select(socks, [], [], wait)
        else:
            executor.spin_once(timeout_sec=wait)
