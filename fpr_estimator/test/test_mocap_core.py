"""MocapCore statistics: the latency of frames whose stamps share the arrival clock only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpr_estimator.bodies import ConfigurationSolver, check_pose
from fpr_estimator.mocap_core import MocapCore
from fpr_model.description import load_description
from fpr_model.model import FprModel


@pytest.fixture(scope="module")
def solver() -> ConfigurationSolver:
    return ConfigurationSolver(FprModel(load_description("3dsr")))


def test_latency_counts_frames_on_one_clock_and_names_the_others(solver):
    core = MocapCore(solver)
    poses = solver.body_poses(solver.model.nominal_configuration())
    for k in range(10):
        stamp = 2.0 + 0.005 * k
        assert core.process(stamp, poses, arrival_s=stamp + 0.004) is not None
    # the simulator's stamps (2 s) arriving on the wall clock (1.7e9 s): no latency of 54 years
    for k in range(10, 15):
        stamp = 2.0 + 0.005 * k
        assert core.process(stamp, poses, arrival_s=1.7e9 + stamp) is not None
    med, mx = core.latency_s()
    assert med == pytest.approx(0.004) and mx == pytest.approx(0.004)
    assert core.counts["stamp_on_other_clock"] == 5
    assert core.published == 15


def test_only_other_clock_frames_leave_the_latency_unknown(solver):
    core = MocapCore(solver)
    poses = solver.body_poses(solver.model.nominal_configuration())
    core.process(1.0, poses, arrival_s=1.7e9)
    assert all(math.isnan(x) for x in core.latency_s())


def test_check_pose_takes_sequences_and_refuses_wrong_shapes():
    h = np.array([0.1, -0.2, 0.3, 0.9])
    pose, why = check_pose([1.0, 2.0, 3.0], tuple(1.003 * h / np.linalg.norm(h)))
    assert why is None
    np.testing.assert_allclose(pose.quat_xyzw, h / np.linalg.norm(h), atol=1e-12)
    np.testing.assert_allclose(pose.position_m, [1.0, 2.0, 3.0])
    assert check_pose([1.0, 2.0], h)[1] == "nan"
    assert check_pose([1.0, 2.0, 3.0], h[:3])[1] == "nan"
    assert check_pose([1.0, 2.0, 3.0], 1.02 * h / np.linalg.norm(h))[1] == "non_unit_quaternion"
