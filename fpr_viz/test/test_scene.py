"""fpr_viz.scene: the /tf tree and the marker shapes against fpr_model's kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from fpr_model import quaternion as quat
from fpr_model.description import load_description
from fpr_viz.scene import THRUST_ARROW_M_PER_N, TRUTH_PREFIX, WORLD_FRAME, RobotScene


@pytest.fixture(scope="module")
def scene():
    return RobotScene(load_description("3dsr"))


def _compose(transforms, child):
    """world -> child by walking parents (independent of RobotScene.body_poses)."""
    by_child = {t.child: t for t in transforms}
    chain = []
    while child != WORLD_FRAME:
        t = by_child[child]
        chain.append(t)
        child = t.parent
    p, r = np.zeros(3), np.eye(3)
    for t in reversed(chain):
        p = p + r @ t.translation_m
        r = r @ quat.to_matrix(t.q_xyzw)
    return p, r


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_world_to_drone_through_the_tree_is_the_tip_and_the_attitude(scene, seed):
    rng = np.random.default_rng(seed)
    q = scene.fpr.random_configuration(rng)
    att = [quat.normalized(rng.normal(size=4)) for _ in range(3)]
    tfs = scene.transforms(q, att, TRUTH_PREFIX)
    tips = scene.fpr.tip_positions(q)
    for k, name in enumerate(scene.drone_names):
        p, r = _compose(tfs, TRUTH_PREFIX + name)
        np.testing.assert_allclose(p, tips[k], atol=1e-9)
        np.testing.assert_allclose(r, quat.to_matrix(att[k]), atol=1e-9)
    p, r = _compose(tfs, TRUTH_PREFIX + "platform")
    np.testing.assert_allclose(p, q[0:3], atol=1e-12)
    np.testing.assert_allclose(r, quat.to_matrix(quat.normalized(q[3:7])), atol=1e-9)


def test_a_drone_without_attitude_is_level(scene):
    q = scene.fpr.nominal_configuration()
    _, r = _compose(scene.transforms(q), "drone2")
    np.testing.assert_allclose(r, np.eye(3), atol=1e-9)


def test_static_mounts_are_the_descriptions(scene):
    st = {t.child: t for t in scene.static_transforms()}
    leg = scene.description.legs[1]
    np.testing.assert_allclose(st["leg2_mount"].translation_m, leg.mount_position_m)
    assert st["leg2_mount"].parent == "platform"


def test_bad_configurations_are_refused_naming_the_problem(scene):
    q = scene.fpr.nominal_configuration()
    bad = q.copy()
    bad[8] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        scene.transforms(bad)
    with pytest.raises(ValueError, match="length 9, expected 10"):
        scene.transforms(q[:-1])
    with pytest.raises(ValueError, match="2 drone attitudes for 3 drones"):
        scene.body_poses(q, [None, None])


def test_thrust_arrows_point_along_the_drone_z_scaled_by_the_thrust(scene):
    q = scene.fpr.nominal_configuration()
    tilt = quat.rpy_to_quat(0.3, 0.0, 0.0)
    poses = scene.body_poses(q, [tilt, None, None])
    shapes = scene.shapes(poses, "estimate", (1, 1, 1, 1), [12.0, None, 5.0])
    arrows = [s for s in shapes if s.kind == "arrow"]
    assert len(arrows) == 2  # none for the drone whose thrust is unknown
    start, end = arrows[0].points
    np.testing.assert_allclose(start, scene.fpr.tip_positions(q)[0], atol=1e-9)
    np.testing.assert_allclose(
        end - start, quat.to_matrix(tilt)[:, 2] * 12.0 * THRUST_ARROW_M_PER_N
    )
    # platform, 3 legs, 3 drones x (body + 4 rotors), 2 arrows; ids unique within the namespace
    assert len(shapes) == 1 + 3 + 3 * 5 + 2
    assert len({s.id for s in shapes}) == len(shapes)
