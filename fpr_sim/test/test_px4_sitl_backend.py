"""The PX4 SITL backend's pure parts (no PX4 needed): its parameter file against the robot
description, the HIL_SENSOR values and frames, the instance ports, the graph's autopilot
variable. The flight on PX4 itself: tests/test_px4_sitl_flight.py (marker px4_sitl)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpr_model.description import load_description
from fpr_sim.autopilot import ConfigError
from fpr_sim.autopilots import px4_sitl as sitl
from fpr_sim.mjcf import ROTOR_AZIMUTHS_RAD, ROTOR_SPIN

G = np.array([0.0, 0.0, -9.81])


def test_rotor_geometry_in_the_parameter_file_is_the_descriptions():
    """CA_ROTORj_PX/PY (FRD) and KM of PX4 motor j are rotor j of every 3dsr drone (mjcf.py)."""
    airframe, params = sitl.load_px4_parameters()
    assert airframe == "none_iris"
    for d in load_description("3dsr").drones:
        for j, (az, spin) in enumerate(zip(ROTOR_AZIMUTHS_RAD, ROTOR_SPIN, strict=True)):
            x_flu, y_flu = d.arm_length_m * math.cos(az), d.arm_length_m * math.sin(az)
            assert params[f"CA_ROTOR{j}_PX"] == pytest.approx(x_flu, abs=1e-5)
            assert params[f"CA_ROTOR{j}_PY"] == pytest.approx(-y_flu, abs=1e-5)  # FRD: y right
            # PX4: KM > 0 turns counter-clockwise seen from above (our spin +1)
            assert params[f"CA_ROTOR{j}_KM"] == pytest.approx(spin * d.yaw_moment_coefficient_m)


#: PX4 parameter -> the emulated inner loop's gain (fpr_sim.autopilot.InnerLoopGains) it sets
PX4_GAINS = {
    "MC_ROLL_P": "roll_p",
    "MC_PITCH_P": "pitch_p",
    "MC_YAW_P": "yaw_p",
    "MC_ROLLRATE_P": "rollrate_p",
    "MC_ROLLRATE_I": "rollrate_i",
    "MC_ROLLRATE_D": "rollrate_d",
    "MC_PITCHRATE_P": "pitchrate_p",
    "MC_PITCHRATE_I": "pitchrate_i",
    "MC_PITCHRATE_D": "pitchrate_d",
    "MC_YAWRATE_P": "yawrate_p",
    "MC_YAWRATE_I": "yawrate_i",
    "MC_YAWRATE_D": "yawrate_d",
    "MC_RR_INT_LIM": "rate_integrator_limit",
    "MC_PR_INT_LIM": "rate_integrator_limit",
    "MC_YR_INT_LIM": "yaw_rate_integrator_limit",
}
#: PX4 v1.17's defaults of those the parameter file leaves alone (PX4's parameter metadata)
PX4_GAIN_DEFAULTS = {
    "MC_YAW_P": 2.8,
    "MC_YAWRATE_P": 0.2,
    "MC_YAWRATE_I": 0.1,
    "MC_YAWRATE_D": 0.0,
    "MC_YR_INT_LIM": 0.3,
}


def test_px4_flies_the_emulated_inner_loops_gains():
    """PX4 SITL's attitude and rate gains (parameter file over PX4's defaults) are sim.yaml's
    emulated ones: both allocate torque alike (PX4's 1/sqrt(2) for a quad X's roll and pitch),
    so the same numbers are the same inner loop."""
    from fpr_sim.core import load_sim_config

    gains = load_sim_config().gains
    _, params = sitl.load_px4_parameters()
    for name, field in PX4_GAINS.items():
        value = params.get(name, PX4_GAIN_DEFAULTS.get(name))
        assert value == pytest.approx(getattr(gains, field), rel=1e-6), name


def test_the_mixer_allocates_as_px4_does():
    """A unit roll or pitch torque moves each motor by 1/sqrt(2) of its range, a unit yaw
    torque by all of it (PX4's ControlAllocationPseudoInverse scale for a quad X)."""
    from fpr_sim.autopilot import InnerLoop
    from fpr_sim.core import load_sim_config

    cfg = load_sim_config()
    loop = InnerLoop(cfg.gains, cfg.thrust_curve, 0.17)
    for r, p, y in loop.mix:
        assert abs(r) == pytest.approx(math.sqrt(0.5)) and abs(p) == pytest.approx(math.sqrt(0.5))
        assert abs(y) == 1.0
    # the thrust curve is linear enough near 0.5 that the motor split shows the allocation
    rel = cfg.thrust_curve.relative_thrust
    fmax = cfg.thrust_curve.max_thrust_n / 4.0
    motors = loop.mix_motors(0.5, 0.2, 0.0, 0.0)
    u = sorted(m / fmax for m in motors)
    assert u[0] == pytest.approx(rel(0.5 - 0.2 * math.sqrt(0.5)), abs=1e-9)
    assert u[-1] == pytest.approx(rel(0.5 + 0.2 * math.sqrt(0.5)), abs=1e-9)


def test_parameter_file_meets_the_relays_requirements():
    """The relays check these at configure (px4_params: check): the file must satisfy them."""
    from fpr_mavlink_bridge.relay_core import (
        PX4_REQUIREMENTS,
        VISION_REQUIREMENTS,
        px4_param_problems,
    )

    _, params = sitl.load_px4_parameters()
    defaults = {"COM_OF_LOSS_T": 1.0, "COM_DISARM_PRFLT": 10.0}  # PX4's, measured (docs/px4.md)
    assert px4_param_problems({**defaults, **params}, PX4_REQUIREMENTS + VISION_REQUIREMENTS) == []


def test_a_parameter_without_its_reason_is_refused(tmp_path):
    p = tmp_path / "px4.yaml"
    p.write_text("px4_sitl:\n  airframe: none_iris\n  parameters:\n    MC_ROLL_P: {value: 6.5}\n")
    with pytest.raises(ConfigError, match="MC_ROLL_P"):
        sitl.load_px4_parameters(p)
    p.write_text("px4_sitl:\n  airframe: none_iris\n  nonsense: 1\n")
    with pytest.raises(ConfigError, match="only"):
        sitl.load_px4_parameters(p)


def test_sensors_at_rest_level_facing_east():
    """Level, at rest, facing world +x (east, NED yaw 90 deg): the accelerometer reads -g on
    FRD z, no rotation, the field's north component on body -y (FRD right = south)."""
    f, w, b, h = sitl.sensor_values(np.eye(3), np.zeros(3), np.zeros(3), 1.5, G)
    assert f == pytest.approx([0.0, 0.0, -9.81])
    assert w == pytest.approx([0.0, 0.0, 0.0])
    n, _, down = sitl.EARTH_FIELD_NED_GAUSS
    assert b == pytest.approx([0.0, -n, down])
    assert h == 1.5


def test_sensors_rolled_and_spinning():
    """Rolled +20 deg about body x (FLU; FRD roll +20, right side down): the specific force has
    -g sin(roll) on FRD y, as PX4 expects (its attitude read +20 deg from this, measured);
    a yaw rate of +1 rad/s (ENU, counter-clockwise) is -1 on FRD z; climbing at 2 m/s^2 adds to
    the specific force."""
    a = math.radians(20.0)
    r = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    f, w, _, _ = sitl.sensor_values(r, np.array([0, 0, 2.0]), np.array([0, 0, 1.0]), 0.0, G)
    assert f == pytest.approx([0.0, -11.81 * math.sin(a), -11.81 * math.cos(a)])
    assert w == pytest.approx([0.0, -math.sin(a), -math.cos(a)])


def test_hil_sensor_fields_are_simulator_mavlinks():
    """SimulatorMavlink.hpp SensorSource: accel, gyro, mag bits 0-8, baro bits 9, 11, 12."""
    assert sitl.FIELDS_ALL == 0x1BFF
    assert sitl.FIELDS_BARO == (1 << 9) | (1 << 11) | (1 << 12)


def test_barometer_and_ports():
    assert sitl.isa_pressure_hpa(0.0) == pytest.approx(1013.25)
    assert sitl.isa_pressure_hpa(100.0) == pytest.approx(1001.3, abs=0.1)  # ~12 Pa per m
    assert sitl.instance_ports(2) == {
        "simulator TCP": 4562,
        "onboard UDP (PX4)": 14582,
        "onboard UDP (companion)": 14542,
        "GCS UDP": 18572,
    }


def test_find_px4_names_what_is_missing(tmp_path, monkeypatch):
    monkeypatch.delenv(sitl.ENV_VAR, raising=False)
    src, why = sitl.find_px4("")
    assert src is None and sitl.ENV_VAR in why
    src, why = sitl.find_px4(str(tmp_path))
    assert src is None and "bin/px4" in why
    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "px4").write_text("")
    assert sitl.find_px4(str(tmp_path))[0] == tmp_path


def test_graph_autopilot_variable():
    """emulated (default): the relays on the emulated PX4s' ports, no vision, no parameter
    protocol, and every argument parses (an empty string is passed as ''); px4_sitl: the relays
    listen where PX4 instance k - 1 sends, feed their drone's MOCAP pose and check PX4's
    parameters; an unknown value of a variable is refused."""
    from fpr_bringup.graph import GraphError, load_graph

    g = load_graph("flight")
    r = g.node("relay2").parameters
    assert g.node("fpr_sim").parameters["autopilot_backend"] == "emulated"
    assert (r["connection"], r["px4_params"], r["vision_body"]) == (
        "udpout:127.0.0.1:14601",
        "skip",
        "",
    )
    assert "vision_body:=''" in g.node("relay2").ros_args()
    g = load_graph("flight", {"autopilot": "px4_sitl", "output": "/tmp/x"})
    r = g.node("relay2").parameters
    assert g.node("fpr_sim").parameters["autopilot_backend"] == "px4_sitl"
    assert g.node("fpr_sim").parameters["px4_output_dir"] == "/tmp/x"
    assert (r["connection"], r["target_system"], r["px4_params"], r["vision_body"]) == (
        "udpin:127.0.0.1:14541",
        2,
        "check",
        "drone2",
    )
    with pytest.raises(GraphError):
        load_graph("flight", {"autopilots": "px4_sitl"})


def test_fly_set_args_put_each_relay_on_its_instances_port_and_id():
    """The `--set` pairs of a flight on instances 3..5: relay k listens where instance 3 + k - 1
    sends (instance_ports) and talks to its system id, as PX4 numbers them."""
    from fpr_bringup.graph import load_graph

    args = sitl.fly_set_args(3, "/opt/px4")
    assert args[::2] == ["--set"] * (len(args) // 2)
    variables = dict(a.split("=", 1) for a in args[1::2])
    assert variables["px4_events_file"] == "/opt/px4/etc/extras/all_events.json.xz"
    g = load_graph("flight", {**variables, "output": "/tmp/x"})
    for k in (1, 2, 3):
        r = g.node(f"relay{k}").parameters
        port = sitl.instance_ports(3 + k - 1)["onboard UDP (companion)"]
        assert (r["connection"], r["target_system"]) == (f"udpin:127.0.0.1:{port}", 3 + k)
