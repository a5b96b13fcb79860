"""The estimator's noise per coordinate group with overrides by joint name (fpr_estimator.noise):
the 3-DSR's resolved values are exactly the filter's before the groups, overrides act on the
named joint only, in the joint group's units, and a bad override is refused by name."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml

from fpr_estimator import noise
from fpr_estimator.kalman import FilterConfig, FprKalmanFilter, filter_config_from_parameters
from fpr_model.description import config_dir, load_description
from fpr_model.model import FprModel


def _shipped_config() -> FilterConfig:
    raw = yaml.safe_load((config_dir() / "params" / "estimator.yaml").read_text())
    params = raw["fpr_estimator"]["ros__parameters"]
    node_only = ("robot", "rate_hz", "publish_on_measurement", "diagnostics_period_s")
    return filter_config_from_parameters(params, ignore=node_only)


def _scalar_diagonals(c: FilterConfig, n: int):
    # the filter's construction before the groups had overrides, kept here as the reference
    return (
        np.array(
            [c.accel_density_linear**2] * 3
            + [c.accel_density_angular**2] * 3
            + [c.accel_density_joint**2] * (n - 6)
        ),
        np.array(
            [c.cv_accel_density_linear**2] * 3
            + [c.cv_accel_density_angular**2] * 3
            + [c.cv_accel_density_joint**2] * (n - 6)
        ),
        np.diag(
            [c.sigma_position_m**2] * 3
            + [c.sigma_rotation_rad**2] * 3
            + [c.sigma_joint_rad**2] * (n - 6)
        ),
    )


@pytest.mark.parametrize("robot", ["3dsr", "4dsr", "6dus"])
def test_without_overrides_the_values_are_the_groups_exactly(robot):
    cfg = _shipped_config()
    assert cfg.joint_overrides == ""
    model = FprModel(load_description(robot))
    kf = FprKalmanFilter(model, cfg)
    qa, qcv, r = _scalar_diagonals(cfg, model.n_q)
    # bit for bit: the 3-DSR's (and every robot's) filter is the one it was
    assert np.array_equal(kf._qa_model, qa)
    assert np.array_equal(kf._qa_cv, qcv)
    assert np.array_equal(kf._R_default, r)


def test_an_override_sets_the_named_joint_only_in_the_groups_units():
    model = FprModel(load_description("6dus"))
    names = model.joint_names
    cfg = dataclasses.replace(
        _shipped_config(),
        joint_overrides=f"{names[2]}: accel_density=0.3 sigma_deg=1.5; {names[7]}: "
        "cv_accel_density=4",
    )
    nd = noise.resolve(cfg, names)
    qa, qcv, r = _scalar_diagonals(cfg, model.n_q)
    k2, k7 = 6 + 2, 6 + 7
    want_qa, want_cv, want_r = qa.copy(), qcv.copy(), np.diag(r).copy()
    want_qa[k2] = 0.3**2
    want_r[k2] = math.radians(1.5) ** 2
    want_cv[k7] = 4.0**2
    np.testing.assert_array_equal(nd.accel_model, want_qa)
    np.testing.assert_array_equal(nd.accel_cv, want_cv)
    np.testing.assert_allclose(nd.measurement_variance, want_r, rtol=1e-15)
    # the filter takes them
    kf = FprKalmanFilter(model, cfg)
    np.testing.assert_array_equal(kf._qa_model, want_qa)


@pytest.mark.parametrize(
    "overrides, expected",
    [
        ("leg2_revv: accel_density=1", "unknown joint 'leg2_revv' .did you mean 'leg2_rev'"),
        ("leg2_rev: accel_densty=1", "unknown parameter 'accel_densty' .did you mean"),
        ("leg2_rev: sigma_deg=fine", "needs a finite number"),
        ("leg2_rev accel_density=1", "is not 'JOINT: key=value"),
        ("leg2_rev: accel_density=-0.1", "accel_density must be >= 0"),
        ("leg2_rev: sigma_deg=0", "sigma_deg must be > 0"),
    ],
)
def test_bad_overrides_name_the_problem(overrides, expected):
    model = FprModel(load_description("3dsr"))
    cfg = dataclasses.replace(_shipped_config(), joint_overrides=overrides)
    with pytest.raises(ValueError, match=expected):
        FprKalmanFilter(model, cfg)


def test_a_robots_own_overrides_apply_under_the_parameter():
    import copy

    from fpr_model.description import parse_description

    raw = copy.deepcopy(load_description("3dsr").raw)
    raw["estimator"] = {"joint_overrides": {"leg2_rev": {"accel_density": 0.3, "sigma_deg": 1}}}
    model = FprModel(parse_description(raw, "x.yaml"))
    cfg = _shipped_config()
    qa, _, r = _scalar_diagonals(cfg, model.n_q)
    kf = FprKalmanFilter(model, cfg)  # the filter reads the description's block
    want = qa.copy()
    want[7] = 0.3**2
    np.testing.assert_array_equal(kf._qa_model, want)
    assert kf._R_default[7, 7] == pytest.approx(math.radians(1.0) ** 2, rel=1e-15)
    # the node's parameter over the robot's, key by key
    cfg = dataclasses.replace(cfg, joint_overrides="leg2_rev: accel_density=0.5")
    nd = noise.resolve(cfg, model.joint_names, model.description.estimator_joint_overrides)
    assert nd.accel_model[7] == 0.5**2
    assert nd.measurement_variance[7] == pytest.approx(math.radians(1.0) ** 2, rel=1e-15)
    # the robot's values are checked like the parameter's
    raw["estimator"] = {"joint_overrides": {"leg2_rev": {"sigma_deg": 0}}}
    with pytest.raises(ValueError, match="sigma_deg must be > 0"):
        FprKalmanFilter(FprModel(parse_description(raw, "x.yaml")), _shipped_config())


def test_a_robot_mapping_built_elsewhere_is_checked_too():
    names = load_description("3dsr").joint_names
    with pytest.raises(ValueError, match="estimator.joint_overrides: unknown joint 'leg1_u_a'"):
        noise.resolve(_shipped_config(), names, {"leg1_u_a": {"sigma_deg": 1.0}})
    with pytest.raises(ValueError, match="unknown parameter 'kp'"):
        noise.resolve(_shipped_config(), names, {"leg1_rev": {"kp": 1.0}})
