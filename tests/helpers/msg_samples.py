"""One filled instance of every fpr_msgs message, with non-trivial values in every field."""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Accel, Pose, Quaternion, Twist, Vector3
from std_msgs.msg import Header

from fpr_msgs.msg import (
    Configuration,
    ControllerDiagnostics,
    DroneCommand,
    DroneStatus,
    Reference,
    State,
)


def _header(k: int) -> Header:
    return Header(stamp=Time(sec=1000 + k, nanosec=123_456_789), frame_id=f"world_{k}")


def _pose() -> Pose:
    p = Pose()
    p.position.x, p.position.y, p.position.z = 0.1, -0.2, 2.5
    h = 0.5 * math.sqrt(2.0)
    p.orientation = Quaternion(x=0.0, y=0.0, z=h, w=h)
    return p


def _twist(a: float) -> Twist:
    return Twist(linear=Vector3(x=a, y=-a, z=2 * a), angular=Vector3(x=0.1, y=0.2, z=-0.3))


def samples() -> dict[str, object]:
    """Topic name -> message; each message type once."""
    cfg = Configuration(
        header=_header(1),
        platform=_pose(),
        joint_positions=[-0.95, -0.94, -0.93],
        joint_names=["leg1_rev", "leg2_rev", "leg3_rev"],
        covariance=[float(i) * 1e-6 for i in range(81)],
        flags=Configuration.FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL | Configuration.FLAG_JUMP,
    )
    state = State(
        header=_header(2),
        platform=_pose(),
        joint_positions=[-0.9, -0.8, -0.7],
        platform_velocity=_twist(0.5),
        joint_velocities=[0.01, 0.02, 0.03],
        covariance=[1e-4] * 324,
        measurement_age_s=0.005,
        stale=True,
    )
    ref = Reference(
        header=_header(3),
        trajectory_time_s=12.5,
        platform=_pose(),
        joint_positions=[-0.95, -0.95, -0.95],
        platform_velocity=_twist(0.25),
        joint_velocities=[0.0, 0.1, -0.1],
        platform_acceleration=Accel(
            linear=Vector3(x=0.0, y=0.3, z=-0.1), angular=Vector3(x=0.0, y=0.0, z=0.4)
        ),
        joint_accelerations=[1.0, -1.0, 0.5],
    )
    cmd = DroneCommand(
        header=_header(4),
        drone_index=2,
        drone_name="drone3",
        thrust_n=12.75,
        attitude=Quaternion(x=0.1, y=-0.2, z=0.3, w=math.sqrt(1 - 0.14)),
        mode=DroneCommand.MODE_HOLD,
    )
    status = DroneStatus(
        header=_header(5),
        drone_index=1,
        drone_name="drone2",
        armed=True,
        flight_mode="OFFBOARD",
        px4_custom_mode=6 << 16,
        offboard_active=True,
        attitude=Quaternion(x=0.0, y=0.0, z=1.0, w=0.0),
        battery_voltage_v=15.5,
        battery_remaining=0.75,
        link=DroneStatus.LINK_DEGRADED,
        heartbeat_age_s=0.25,
        packet_loss_percent=1.5,
        signature_rejected_count=3,
        last_command_age_s=0.004,
        streaming=True,
        last_thrust_normalized=0.5,
        rejected_command_count=7,
    )
    diag = ControllerDiagnostics(
        header=_header(6),
        state=ControllerDiagnostics.STATE_TRACKING,
        trajectory_time_s=33.0,
        error=[0.01 * i for i in range(9)],
        velocity_error=[-0.01 * i for i in range(9)],
        integral=[0.001 * i for i in range(9)],
        alpha_f=[float(i) for i in range(9)],
        thrust_n=[10.0, 11.0, 18.0],
        thrust_saturated=[False, False, True],
        cond_j=12.5,
        compute_time_us=80.0,
        message="drone3 thrust clamped to 18 N",
    )
    return {
        "/fpr_test/configuration": cfg,
        "/fpr_test/state": state,
        "/fpr_test/reference": ref,
        "/fpr_test/drone_command": cmd,
        "/fpr_test/drone_status": status,
        "/fpr_test/controller_diagnostics": diag,
    }
