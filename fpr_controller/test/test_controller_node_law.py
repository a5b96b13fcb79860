"""The node's `law` parameter switches between the cascade and the baseline with the same
plumbing: State in -> DroneCommands out; at rest on the reference the cascade commands the hover
forces of the whole robot, the baseline only each drone's own weight."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from fpr_controller.controller_node import ControllerNode
from fpr_controller.laws.baseline import BaselineController
from fpr_controller.laws.cascade import CascadeController
from fpr_controller.test.test_controller_node import _active_with_peer, _spin_until, _state_msg
from fpr_model.description import load_description
from fpr_model.model import FprModel
from fpr_model.trajectory import load_trajectory
from fpr_msgs.msg import DroneCommand

HOVER = """name: hover
waypoints:
  - {t_s: 0.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 60.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
"""


def _fly_one_step(ctx, law: str | None, tmp_path):
    """Configure/activate with `law` on a hover reference (so the wall-clock time between start
    and the state does not matter), start, send one state at rest on it; returns (controller
    type, thrusts of the three drones, the law named in /diagnostics, model, q)."""
    traj_file = tmp_path / "hover.yaml"
    traj_file.write_text(HOVER)
    node = ControllerNode(
        context=ctx,
        parameter_overrides=[
            Parameter("trigger", value="state"),
            # states stamped 5-7 s on the wall clock: the stamp window has its own tests
            Parameter("stamp_window_s", value=1e10),
            Parameter("trajectory", value=str(traj_file)),
            *([] if law is None else [Parameter("law", value=law)]),
        ],
    )
    peer, ex, cmds, arrays, pub, start = _active_with_peer(ctx, node, "fpr_controller_law_peer")
    try:
        fut = start.call_async(Trigger.Request())
        assert _spin_until(ex, fut.done)
        assert fut.result().success, fut.result().message
        model = FprModel(load_description("3dsr"))
        q0 = load_trajectory(str(traj_file), model.joint_names).sample(0.0).q
        pub.publish(_state_msg(q0, np.zeros(model.n_q), 6))

        def got():
            return all(any(c.header.stamp.sec == 6 for c in cmds[k]) for k in cmds) and any(
                _state_stamp(a) == 6.0 for a in arrays
            )

        assert _spin_until(ex, got)
        thrust = [[c for c in cmds[k] if c.header.stamp.sec == 6][-1].thrust_n for k in cmds]
        modes = {[c for c in cmds[k] if c.header.stamp.sec == 6][-1].mode for k in cmds}
        assert modes == {DroneCommand.MODE_TRACKING}
        status = [a for a in arrays if _state_stamp(a) == 6.0][-1].status[0]
        named = {kv.key: kv.value for kv in status.values}["law"]
        return type(node.controller), np.array(thrust), named, model, q0
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()


def test_law_cascade_is_the_default_and_uses_the_model(ctx, tmp_path):
    kind, thrust, named, model, q0 = _fly_one_step(ctx, None, tmp_path)
    assert kind is CascadeController and named == "cascade"
    hover = np.linalg.norm(model.hover_forces(q0).reshape(3, 3), axis=1)
    np.testing.assert_allclose(thrust, hover, rtol=1e-6)


def test_law_baseline_flies_each_drone_on_its_own_weight(ctx, tmp_path):
    kind, thrust, named, model, _ = _fly_one_step(ctx, "baseline", tmp_path)
    assert kind is BaselineController and named == "baseline"
    np.testing.assert_allclose(
        thrust, model.drone_masses_kg * model.description.gravity_m_s2, rtol=1e-9
    )


@pytest.mark.parametrize(
    "override, match",
    [
        (Parameter("law", value="pid"), "parameter law"),
        (Parameter("baseline_ki", value=[30.0]), "baseline_ki[0]"),
        (Parameter("baseline_kp", value=[1.0, 2.0]), "baseline_kp"),
    ],
)
def test_bad_law_parameters_are_refused_at_configure(ctx, override, match):
    overrides = [override]
    if override.name != "law":
        overrides.append(Parameter("law", value="baseline"))
    node = ControllerNode(context=ctx, parameter_overrides=overrides)
    try:
        assert node.trigger_configure() != TransitionCallbackReturn.SUCCESS
        assert match in node.last_error
    finally:
        node.destroy_node()


def _state_stamp(a) -> float:
    """The stamp of the state a /diagnostics array was computed from (its header: wall time)."""
    kv = {k.key: k.value for k in a.status[0].values}
    return float(kv.get("state_stamp_s", "nan"))
