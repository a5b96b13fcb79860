"""Bad input on the pure cores (issue 9, part 2), property-based (hypothesis): the robot
description loader, FprModel.validate_state, the relay's command validation and conversion, the
controller's state input, the estimator's MOCAP pose/sample filters, the simulator's fault
schedule parser. Each either accepts the input and then produces only finite, in-range values,
or rejects it with its own typed error naming the problem; nothing else is ever raised."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpr_model.description import (
    DescriptionError,
    RobotDescription,
    config_dir,
    load_description,
    parse_description,
)
from fpr_model.model import FprModel, InvalidStateError

SETTINGS = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


@pytest.fixture(scope="module")
def raw_3dsr() -> dict:
    return yaml.safe_load((config_dir() / "robots" / "3dsr.yaml").read_text())


@pytest.fixture(scope="module")
def model() -> FprModel:
    return FprModel(load_description("3dsr"))


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


def _set(node, path, value):
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


def _delete(node, path):
    for p in path[:-1]:
        node = node[p]
    del node[path[-1]]


# ------------------------------------------------------------------------ robot description
@SETTINGS
@given(data=st.data())
def test_description_with_any_field_replaced_or_removed_never_raises_anything_else(raw_3dsr, data):
    d = copy.deepcopy(raw_3dsr)
    paths = [p for p in _paths(d) if p]
    for _ in range(data.draw(st.integers(1, 3))):
        paths = [p for p in _paths(d) if p]
        path = data.draw(st.sampled_from(paths))
        if data.draw(st.booleans()):
            _set(d, path, data.draw(junk))
        else:
            _delete(d, path)
    try:
        desc = parse_description(d, "hypothesis")
    except DescriptionError as exc:
        assert str(exc)  # names the problem
        return
    assert isinstance(desc, RobotDescription)
    for dr in desc.drones:
        assert math.isfinite(dr.mass_kg) and dr.mass_kg > 0
        assert math.isfinite(dr.max_thrust_n) and dr.max_thrust_n > 0


@SETTINGS
@given(
    data=st.recursive(
        junk,
        lambda c: (
            st.lists(c, max_size=3)
            | st.dictionaries(
                st.sampled_from(["name", "platform", "legs", "drone", "chain", "mass_kg", "joint"]),
                c,
                max_size=4,
            )
        ),
        max_leaves=12,
    )
)
def test_description_from_random_structures_raises_only_description_error(data):
    try:
        parse_description(data, "random")
    except DescriptionError:
        pass


def test_malformed_description_file_is_a_description_error(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_bytes(b"name: x\nplatform: [unclosed\n\x00\xff")
    with pytest.raises(DescriptionError):
        load_description(p)
    p.write_text("")
    with pytest.raises(DescriptionError):
        load_description(p)


# ---------------------------------------------------------------------------- model state
@SETTINGS
@given(
    q=st.lists(any_float, min_size=0, max_size=14),
    v=st.one_of(st.none(), st.lists(any_float, min_size=0, max_size=12)),
)
def test_validate_state_accepts_only_finite_right_sized_unit_states(model, q, v):
    qa = np.array(q, dtype=float)
    va = None if v is None else np.array(v, dtype=float)
    try:
        model.validate_state(qa, va)
    except InvalidStateError as exc:
        assert str(exc)
        return
    assert qa.shape == (model.nq_config,) and np.all(np.isfinite(qa))
    assert abs(np.linalg.norm(qa[3:7]) - 1.0) < 1e-2
    if va is not None:
        assert va.shape == (model.n_q,) and np.all(np.isfinite(va))


# ----------------------------------------------------------------------- relay conversions
@pytest.fixture(scope="module")
def curve():
    from fpr_mavlink_bridge.thrust_curve import load_thrust_curve

    return load_thrust_curve(config_dir() / "params" / "thrust_curve.yaml")


@SETTINGS
@given(
    thrust=any_float,
    q=st.lists(any_float, min_size=0, max_size=6),
    index=st.integers(-2, 4),
    name=st.sampled_from(["", "drone1", "drone2", "x"]),
    voltage=st.one_of(st.just(math.nan), st.floats(0.0, 30.0)),
)
def test_relay_never_turns_a_command_into_a_nan_or_out_of_range_setpoint(
    curve, thrust, q, index, name, voltage
):
    from fpr_mavlink_bridge.relay_core import (
        Command,
        CommandRejected,
        RelayConfig,
        command_to_setpoint,
        validate_command,
    )

    cfg = RelayConfig()
    cmd = Command(index, name, thrust, tuple(q))
    try:
        qn = validate_command(cmd, cfg)
    except CommandRejected as exc:
        assert str(exc)
        return
    sp = command_to_setpoint(qn, thrust, curve, voltage)
    assert all(math.isfinite(c) for c in sp.q_ned_frd_wxyz)
    assert abs(math.sqrt(sum(c * c for c in sp.q_ned_frd_wxyz)) - 1.0) < 1e-9
    assert math.isfinite(sp.thrust_normalized) and 0.0 <= sp.thrust_normalized <= 1.0


# ------------------------------------------------------------------------ controller input
@pytest.fixture(scope="module")
def controller(model):
    from fpr_controller.config import default_config
    from fpr_controller.laws.cascade import CascadeController
    from fpr_model.trajectory import load_trajectory

    traj = load_trajectory("fault_hover", joint_names=model.joint_names)
    c = CascadeController(model, traj, default_config(model.n_q))
    q0 = model.nominal_configuration()
    assert c.set_state(0.0, q0, np.zeros(model.n_q), stamp_s=0.0) is None
    ok, msg = c.start(0.0)
    assert ok, msg
    return c


@SETTINGS
@given(
    q=st.lists(any_float, min_size=0, max_size=12),
    v=st.lists(any_float, min_size=0, max_size=11),
    stamp=st.floats(-1e9, 1e9),
    stale=st.booleans(),
    near=st.booleans(),
)
def test_controller_rejects_bad_states_and_never_outputs_nan(
    model, controller, q, v, stamp, stale, near
):
    if near:  # a plausible state with one field perturbed
        qa = model.nominal_configuration().copy()
        qa[: min(len(q), qa.size)] += np.nan_to_num(np.array(q[: qa.size]), nan=np.nan) * 1e-3
        va = np.zeros(model.n_q)
    else:
        qa, va = np.array(q, dtype=float), np.array(v, dtype=float)
    controller.set_state(1.0, qa, va, stamp_s=stamp, stale=stale)
    out = controller.step(1.0 + 0.005)
    assert np.all(np.isfinite(out.thrust_n)) and np.all(np.isfinite(out.attitude_xyzw))
    assert np.allclose(np.linalg.norm(out.attitude_xyzw, axis=1), 1.0, atol=1e-6)
    lim = max(d.max_thrust_n for d in model.description.drones)
    assert np.all(out.thrust_n >= 0) and np.all(out.thrust_n <= lim + 1e-9)


# ------------------------------------------------------------------------- estimator input
@SETTINGS
@given(p=st.lists(any_float, min_size=0, max_size=5), h=st.lists(any_float, min_size=0, max_size=6))
def test_mocap_pose_check_accepts_only_finite_unit_poses(p, h):
    from fpr_estimator.bodies import check_pose

    pose, reason = check_pose(np.array(p), np.array(h))
    if pose is None:
        assert reason in ("nan", "non_unit_quaternion")
    else:
        assert np.all(np.isfinite(pose.position_m)) and pose.position_m.shape == (3,)
        assert abs(np.linalg.norm(pose.quat_xyzw) - 1.0) < 1e-9


@SETTINGS
@given(
    samples=st.lists(
        st.tuples(
            st.floats(-1e6, 1e6) | any_float,
            st.lists(st.floats(-10, 10) | any_float, min_size=10, max_size=10),
        ),
        min_size=1,
        max_size=30,
    )
)
def test_sample_gate_rejects_nan_non_unit_and_old_stamps(samples):
    from fpr_estimator.sample_filter import SampleGate

    g = SampleGate()
    last = -math.inf
    for stamp, q in samples:
        r = g.check(stamp, np.array(q))
        if r.accepted:
            assert math.isfinite(stamp) and stamp > last and np.all(np.isfinite(q))
            assert abs(np.linalg.norm(q[3:7]) - 1.0) <= 0.01
            last = stamp
        else:
            assert r.reason in ("nan", "non_unit_quaternion", "duplicate", "out_of_order")
    assert g.accepted + sum(v for k, v in g.counts.items() if k != "jump") == len(samples)


# ---------------------------------------------------------------------- sim fault schedule
@SETTINGS
@given(
    w=st.lists(any_float, max_size=5),
    b=st.lists(any_float, max_size=7),
    lim=st.lists(any_float, max_size=4),
)
def test_fault_schedule_parameters_are_checked(w, b, lim):
    from fpr_sim.autopilot import ConfigError
    from fpr_sim.realism import FaultSchedule

    try:
        f = FaultSchedule.from_flat(w, b, lim, n_drones=3)
    except ConfigError as exc:
        assert str(exc).split(":")[0] in (
            "mocap_dropout_windows",
            "mavlink_blackout",
            "thrust_limit_n",
        )
        return
    assert all(math.isfinite(x) for pair in f.mocap_dropout_windows for x in pair)
    assert all(0 <= d < 3 for d, _, _ in f.mavlink_blackouts)
    assert len(f.thrust_limit_n) <= 3


def test_fault_schedule_windows():
    from fpr_sim.realism import FaultSchedule

    f = FaultSchedule.from_flat([4.0, 0.3], [2, 9.0, 1.5], [0.0, 12.0])
    assert not f.mocap_dropped(None) and not f.mocap_dropped(3.99)
    assert f.mocap_dropped(4.0) and f.mocap_dropped(4.29) and not f.mocap_dropped(4.3)
    assert f.link_blacked_out(2, 9.5) and not f.link_blacked_out(1, 9.5)
    assert not f.link_blacked_out(2, 10.5) and not f.link_blacked_out(2, None)
