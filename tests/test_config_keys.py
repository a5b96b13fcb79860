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
