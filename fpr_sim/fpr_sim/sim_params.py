"""The fpr_sim node's parameters (no rclpy): the table it declares and prints `--help` from, the
choices each string parameter admits, and the emulated autopilot's parameters (sim.yaml)."""

from __future__ import annotations

import math
from typing import Any

from fpr_sim.autopilot import ConfigError, InnerLoopGains, OffboardConfig
from fpr_sim.autopilots import BACKENDS

# name -> (default, description, range or None)
PARAMS: dict[str, tuple] = {
    "robot": ("3dsr", "robot description: name under config/robots or a path", None),
    "realism_file": ("realism.yaml", "realism profiles file (config/params name or path)", None),
    "realism_profile": ("ideal", "realism profile name in realism_file (ideal | paper)", None),
    "seed": (0, "seed of every random effect (reproducible runs)", (0, 2**31 - 1)),
    "thrust_curve_file": ("thrust_curve.yaml", "shared thrust curve (normalized <-> N)", None),
    "physics_rate_hz": (1000.0, "MuJoCo physics rate [Hz]", (100.0, 20000.0)),
    "control_period_s": (0.005, "control period [s], a multiple of the physics step", (1e-4, 1.0)),
    "inner_loop_rate_hz": (250.0, "emulated PX4 attitude/rate loop rate [Hz]", (10.0, 20000.0)),
    "mocap_rate_hz": (200.0, "MOCAP sample rate [Hz] (100-200 typical)", (10.0, 1000.0)),
    "clock_mode": ("lockstep", "lockstep | realtime", None),
    "command_source": ("direct", "direct (DroneCommand topics) | mavlink (UDP per drone)", None),
    "autopilot_backend": (
        "emulated",
        "the drones' autopilots (fpr_sim.autopilots): emulated (our PX4 emulation, served on "
        "UDP per drone with command_source mavlink) | px4_sitl (one real PX4 SITL process per "
        "drone in lockstep; the relays talk to PX4's own ports, the lockstep waits on the "
        "DroneCommand topics' stamps)",
        None,
    ),
    "px4_sitl_root": (
        "",
        "px4_sitl: a PX4 SITL build (a directory with bin/px4 and etc/, or a px4-sitl tarball); "
        "empty = $FPR_PX4_SITL",
        None,
    ),
    "px4_params_file": (
        "px4_sitl.yaml",
        "px4_sitl: PX4 airframe and parameters (config/params name or path)",
        None,
    ),
    "px4_output_dir": (
        "out/px4_sitl",
        "px4_sitl: PX4 working dirs go to <dir>/px4/wd_<k>, consoles to <dir>/logs/px4_<k>.log",
        None,
    ),
    "px4_instance_base": (
        0,
        "px4_sitl: drone k runs PX4 instance base + k - 1 (system id base + k; MAVLink onboard "
        "UDP 14580 + instance, companion side 14540 + instance; simulator TCP 4560 + instance)",
        (0, 9),
    ),
    "px4_setpoint_barrier": (
        False,
        "px4_sitl: the lockstep waits for each relay's /fpr/drone<k>/px4_holds (PX4 holds the "
        "set-point, the relay's px4_setpoint_barrier) instead of the DroneCommand stamps, so "
        "that a set-point acts from the same HIL step on every run",
        None,
    ),
    "mavlink_base_port": (14600, "drone k listens on UDP base_port + k", (1, 65000)),
    "mavlink_bind_address": ("127.0.0.1", "address the MAVLink endpoints bind", None),
    "mavlink_signing_key_file": (
        "",
        "MAVLink 2 signing key file ({k} in the path: the drone's number); empty = signing off",
        None,
    ),
    "telemetry_rate_hz": (
        50.0,
        "ATTITUDE/ATTITUDE_QUATERNION/LOCAL_POSITION_NED rate [Hz]",
        (1.0, 500.0),
    ),
    "heartbeat_rate_hz": (
        1.0,
        "emulated autopilot HEARTBEAT rate [Hz] (PX4: 1), in simulated time and at least in wall "
        "time (the relay's link monitor runs on the wall clock)",
        (0.2, 50.0),
    ),
    "lockstep_wait_warn_s": (
        2.0,
        "wall time waiting for commands before a warning [s]",
        (0.01, 3600.0),
    ),
    "lockstep_max_wait_s": (
        0.0,
        "> 0: stop waiting after this wall time and step with the last commands (tests only) [s]",
        (0.0, 3600.0),
    ),
    "lockstep_gate": (
        "clock",
        "lockstep waits for commands stamped >= the period start (clock) or, when MOCAP samples "
        "were delivered at the period start, for commands stamped >= that delivery time (mocap: "
        "the graph's commands answer each MOCAP frame; none delivered: no wait)",
        None,
    ),
    "stamp_window_s": (
        0.05,
        "lockstep: command stamps (MAVLink time_boot_ms) more than this ahead of the simulated "
        "time are dropped and counted, never taken as answers (a few control periods) [s]",
        (1e-3, 3600.0),
    ),
    "lockstep_command_delay_periods": (
        0,
        "lockstep with MAVLink commands: 0 = each period's set-points answer that period's MOCAP "
        "frame (the sim waits for them before stepping); 1 = they answer the previous frame and "
        "take effect one control period later (a period of computing and link delay), so the "
        "sim steps while the graph computes (pipelined)",
        (0, 1),
    ),
    "initial_drone_yaw": (
        "zero",
        "drones start level facing world x (zero) or facing away from the platform along their "
        "leg's mount direction (along_leg: as they sit on a stand, and as the controller's "
        "default heading)",
        None,
    ),
    "before_first_commands": (
        "hold",
        "lockstep, before every drone's first command: hold t = 0 (reproducible from t = 0) or "
        "run at real time on the stand (nodes on simulated time can start)",
        None,
    ),
    "mocap_output": (
        "pose_topics",
        "MOCAP output: pose_topics (geometry_msgs/PoseStamped on /mocap/<body>/pose, as VRPN-like "
        "drivers) | frame (one fpr_msgs/MocapFrame per frame on /mocap/frame, as QTM delivers it)",
        None,
    ),
    "mocap_dropped_as_nan": (
        False,
        "publish a dropped body as a NaN pose (as QTM reports untracked bodies) instead of "
        "leaving it out, so a receiver knows the frame is complete",
        None,
    ),
    "ground_truth_rate_hz": (
        100.0,
        "ground-truth publication rate, simulated time [Hz]",
        (1.0, 1000.0),
    ),
    "battery_voltage_v": (12.6, "battery voltage reported in SYS_STATUS [V]", (1.0, 60.0)),
    "latency_file": (
        "",
        "MAVLink mode: write each drone's end-to-end latencies (wall time from the MOCAP frame's "
        "publication to the first SET_ATTITUDE_TARGET stamped with its time) to this JSON file "
        "at exit; empty = off",
        None,
    ),
    "trace_file": (
        "",
        "write a wall-clock trace of the MOCAP frame publications (fpr_model.stamp_trace; "
        "frame topic only) to this JSON file at exit; empty = off",
        None,
    ),
}

#: name -> the values a string parameter admits, in the order they are checked
CHOICES: dict[str, tuple[str, ...]] = {
    "clock_mode": ("lockstep", "realtime"),
    "command_source": ("direct", "mavlink"),
    "autopilot_backend": BACKENDS,
    "initial_drone_yaw": ("zero", "along_leg"),
    "lockstep_gate": ("clock", "mocap"),
    "mocap_output": ("pose_topics", "frame"),
    "before_first_commands": ("hold", "realtime"),
}

#: the first three are named "parameter <name>" in their error (as the node always said)
_PREFIXED = ("clock_mode", "command_source", "autopilot_backend")

#: fault-injection arrays (DOUBLE_ARRAY parameters, unset = none): name -> description
FAULT_ARRAYS: dict[str, str] = {
    "mocap_dropout_windows": (
        "fault injection: [start_s, duration_s, ...] in flight time (simulated s since the "
        "stand let go): every MOCAP body missing in each window; unset = none"
    ),
    "mavlink_blackout": (
        "fault injection: [drone_index, start_s, duration_s, ...] in flight time: that "
        "drone's MAVLink endpoint ignores everything and sends nothing; unset = none"
    ),
    "thrust_limit_n": (
        "fault injection: per drone, the collective thrust its motors really give [N] "
        "(0 = the description's); the autopilot and controller are not told; unset = none"
    ),
}

INITIAL_CONFIGURATION_HELP = (
    "q (n_q + 1) = [xi_p, h_p x y z w, joints] at start; unset = the "
    "description's nominal configuration"
)


def check_choices(params: dict[str, Any]) -> None:
    """ConfigError naming the first string parameter outside its CHOICES, and the one
    combination refused (a command delay needs the emulated autopilots' MAVLink endpoints)."""
    for name, allowed in CHOICES.items():
        value = params[name]
        if value in allowed:
            continue
        if name in _PREFIXED:
            raise ConfigError(f"parameter {name} = {value!r}: must be one of {allowed}")
        options = " or ".join(repr(a) for a in allowed)
        raise ConfigError(f"{name} = {value!r}: must be {options}")
    if int(params["lockstep_command_delay_periods"]) and (
        params["command_source"] != "mavlink" or params["autopilot_backend"] == "px4_sitl"
    ):
        raise ConfigError(
            "lockstep_command_delay_periods = 1 needs command_source = mavlink (the emulated "
            "autopilots hold the set-points for a period)"
        )


def autopilot_parameters() -> list[tuple[str, Any, str, bool]]:
    """(name, default, description, ranged) of the emulated autopilot's parameters: the inner
    loop's gains (rates in deg/s, ranged [0, 1e4]) and the commander's settings, each under
    `autopilot.`."""
    out: list[tuple[str, Any, str, bool]] = []
    g = InnerLoopGains()
    for f in g.__dataclass_fields__:
        key = f[: -len("_rad_s")] + "_deg_s" if f.endswith("_rad_s") else f
        val = getattr(g, f)
        val = math.degrees(val) if f.endswith("_rad_s") else float(val)
        out.append(
            (
                f"autopilot.{key}",
                val,
                f"emulated PX4 inner loop: {key} (config/params/sim.yaml)",
                True,
            )
        )
    ob = OffboardConfig()
    for f in ob.__dataclass_fields__:
        if f == "initial_main_mode":
            continue
        out.append(
            (f"autopilot.{f}", getattr(ob, f), f"emulated PX4 commander: {f} (sim.yaml)", False)
        )
    return out
