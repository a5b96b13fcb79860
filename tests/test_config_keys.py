"""Issue 26, finding 9: an unknown key in a YAML file the project reads is refused before
anything starts, naming the file, the key's path and the closest valid key (fpr_common.keys).
Here: trajectories and realism profiles (the graph and --set: tests/test_graph_and_launch.py;
params files: each node at its start, tests/test_config_keys.py::test_params_file_*)."""

from __future__ import annotations

import pytest
import yaml

from fpr_model.trajectory import TrajectoryError, load_trajectory
from fpr_sim.realism import ConfigError, load_realism

WP = {"t_s": 0.0, "platform_position_m": [0, 0, 1], "platform_rpy_deg": [0, 0, 0]}


def _traj(tmp_path, top=None, wp=None):
    data = {
        "name": "t",
        "waypoints": [
            {**WP, "joint_positions": [0.0]},
            {**WP, "t_s": 1.0, "joint_positions": [0.0]},
        ],
    }
    data.update(top or {})
    data["waypoints"][1].update(wp or {})
    p = tmp_path / "t.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_trajectory_unknown_keys_are_refused(tmp_path):
    assert load_trajectory(_traj(tmp_path)).duration_s == pytest.approx(1.0)
    with pytest.raises(
        TrajectoryError,
        match=r"t.yaml: polynomial_degre: unknown key \(did you mean 'polynomial_degree'",
    ):
        load_trajectory(_traj(tmp_path, top={"polynomial_degre": 7}))
    with pytest.raises(
        TrajectoryError,
        match=r"t.yaml: waypoints\[1\].platform_rpy_dg: unknown key \(did you mean 'platform_rpy_d",
    ):
        load_trajectory(_traj(tmp_path, wp={"platform_rpy_dg": [0, 0, 0]}))


def test_realism_unknown_keys_are_refused(tmp_path):
    p = tmp_path / "realism.yaml"
    p.write_text(yaml.safe_dump({"profiles": {"x": {"gusts": {"std_n": 0.5}}}}))
    assert load_realism("x", p).gust_std_n == pytest.approx(0.5)
    p.write_text(yaml.safe_dump({"profiles": {"x": {"gusts": {"std_nn": 0.5}}}}))
    with pytest.raises(
        ConfigError,
        match=r"realism.yaml: profiles.x.gusts.std_nn: unknown key \(did you mean 'std_n'",
    ):
        load_realism("x", p)
    p.write_text(yaml.safe_dump({"profiles": {"x": {"gust": {"std_n": 0.5}}}}))
    with pytest.raises(ConfigError, match=r"profiles.x.gust: unknown key \(did you mean 'gusts'"):
        load_realism("x", p)
    p.write_text(yaml.safe_dump({"profiles": {"x": {}}, "profile": {}}))
    with pytest.raises(
        ConfigError, match=r"realism.yaml: profile: unknown key \(did you mean 'profiles'"
    ):
        load_realism("x", p)


def test_params_file_unknown_key_stops_the_node_naming_file_and_closest(tmp_path):
    """A params file's misspelt key (ROS ignores undeclared parameters: the node ran on its
    default) stops fpr_estimator at its start, exit 2, naming the file, the key's path and the
    closest parameter."""
    import subprocess
    import sys

    f = tmp_path / "estimator.yaml"
    f.write_text(yaml.safe_dump({"fpr_estimator": {"ros__parameters": {"stale_aftr_s": 0.2}}}))
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "fpr_estimator.estimator_node",
            "--ros-args",
            "--params-file",
            str(f),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2, (p.returncode, p.stdout[-2000:], p.stderr[-2000:])
    assert (
        f"{f}: fpr_estimator.ros__parameters.stale_aftr_s: unknown key "
        "(did you mean 'stale_after_s'?)"
    ) in p.stderr, p.stderr[-2000:]


def test_lifecycle_nodes_refuse_an_unknown_parameter_at_configure():
    import rclpy
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    from fpr_controller.controller_node import ControllerNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = ControllerNode(context=ctx, parameter_overrides=[Parameter("gorund_z_m", value=0.1)])
        try:
            assert node.trigger_configure() != TransitionCallbackReturn.SUCCESS
            assert "gorund_z_m: unknown key (did you mean 'ground_z_m'?)" in node.last_error
        finally:
            node.destroy_node()
    finally:
        ctx.try_shutdown()
