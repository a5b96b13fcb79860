"""The sim node's parameter table and checks, its message conversions and latency log (no ROS
graph)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fpr_common.stamp_window import time_msg
from fpr_sim.autopilot import ConfigError
from fpr_sim.core import DroneTruth
from fpr_sim.latency import LatencyLog
from fpr_sim.messages import drone_wrench_msg, mocap_frames, state_msg
from fpr_sim.realism import MocapSample
from fpr_sim.sim_params import CHOICES, PARAMS, autopilot_parameters, check_choices


def _defaults() -> dict:
    return {k: v[0] for k, v in PARAMS.items()}


def test_the_defaults_pass_and_every_choice_parameter_has_its_default_among_its_choices():
    check_choices(_defaults())
    for name, allowed in CHOICES.items():
        assert PARAMS[name][0] in allowed


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("clock_mode", "parameter clock_mode = 'fast': must be one of ('lockstep', 'realtime')"),
        ("mocap_output", "mocap_output = 'fast': must be 'pose_topics' or 'frame'"),
        ("before_first_commands", "before_first_commands = 'fast': must be 'hold' or 'realtime'"),
    ],
)
def test_a_value_outside_its_choices_is_refused_by_name(name, message):
    p = _defaults() | {name: "fast"}
    with pytest.raises(ConfigError) as exc:
        check_choices(p)
    assert str(exc.value) == message


def test_a_command_delay_needs_the_emulated_mavlink_endpoints():
    with pytest.raises(ConfigError, match="needs command_source = mavlink"):
        check_choices(_defaults() | {"lockstep_command_delay_periods": 1})
    check_choices(_defaults() | {"lockstep_command_delay_periods": 1, "command_source": "mavlink"})


def test_autopilot_rates_are_declared_in_degrees_per_second():
    ap = {name: (val, ranged) for name, val, _, ranged in autopilot_parameters()}
    rates = [n for n in ap if n.endswith("_deg_s")]
    assert rates and all(ap[n][1] for n in rates)
    assert not any(n.endswith("_rad_s") for n in ap)


def test_mocap_frames_group_samples_by_exposure_time_oldest_first():
    q = (0.0, 0.0, 0.0, 1.0)
    samples = [
        MocapSample(0.010, "platform", np.zeros(3), q),
        MocapSample(0.005, "drone1", np.ones(3), q),
        MocapSample(0.010, "drone1", np.ones(3), q),
    ]
    frames = mocap_frames(samples)
    assert [t for t, _ in frames] == [0.005, 0.010]
    assert list(frames[1][1].body_names) == ["platform", "drone1"]
    assert frames[1][1].header.stamp.nanosec == 10_000_000


def test_state_and_wrench_messages_carry_the_numbers_in_order():
    q = np.arange(10, dtype=float)
    v = np.arange(9, dtype=float) + 100
    s = state_msg(q, v, time_msg(1.5))
    assert s.header.stamp.sec == 1 and s.header.stamp.nanosec == 500_000_000
    assert (s.platform.orientation.x, s.platform.orientation.w) == (3.0, 6.0)
    assert list(s.joint_positions) == [7.0, 8.0, 9.0] and s.platform_velocity.angular.z == 105.0
    d = DroneTruth(
        np.zeros(3), np.zeros(3), np.array([0, 0, 0, 1.0]), np.zeros(3), 9.5,
        np.array([0.1, 0.2, 0.3]), True, "OFFBOARD",
    )  # fmt: skip
    w = drone_wrench_msg(d, "drone2", time_msg(0.0))
    assert w.header.frame_id == "drone2" and w.wrench.force.z == 9.5
    assert w.wrench.torque.z == pytest.approx(0.3)


def test_latency_is_measured_from_the_frame_to_the_first_setpoint_answering_it(tmp_path):
    log = LatencyLog(2)
    log.frame_published(0.010, wall_s=100.0)
    log.setpoint(0, 0.010, wall_s=100.003)
    log.setpoint(0, 0.010, wall_s=100.009)  # a second answer to the same frame: not counted
    log.setpoint(1, 0.020, wall_s=100.004)  # no such frame published
    s = log.summary()
    assert s["drone1"]["count"] == 1 and math.isclose(s["drone1"]["median_ms"], 3.0, rel_tol=1e-6)
    assert s["drone2"]["count"] == 0 and s["drone2"]["median_ms"] is None
    lines = log.write(tmp_path / "out" / "latency.json")
    assert len(lines) == 1 and lines[0].startswith("drone1: MOCAP -> SET_ATTITUDE_TARGET")
    assert json.loads((tmp_path / "out" / "latency.json").read_text())["drone1"]["count"] == 1
