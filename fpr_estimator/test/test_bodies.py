"""Rigid-body poses -> q (bodies.py) and the sample gate (sample_filter.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpr_estimator import bodies
from fpr_estimator.bodies import BodyMap, BodyPose, ConfigurationSolver, check_pose
from fpr_estimator.model_plant import noisy_body_poses
from fpr_estimator.sample_filter import SampleGate
from fpr_model import quaternion as quat
from fpr_model.description import load_description
from fpr_model.model import FprModel


@pytest.fixture(scope="module", params=["3dsr", "6dus"])
def solver(request) -> ConfigurationSolver:
    """The direct path alone (fit_platform_and_drones off): which bodies give which coordinates."""
    return ConfigurationSolver(
        FprModel(load_description(request.param)), fit_platform_and_drones=False
    )


@pytest.fixture(scope="module", params=["3dsr", "6dus"])
def fit_solver(request) -> ConfigurationSolver:
    return ConfigurationSolver(FprModel(load_description(request.param)))


def _err(model: FprModel, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    return np.abs(model.difference(q0, q1))


def test_flags_match_message_constants():
    from fpr_msgs.msg import Configuration

    assert bodies.FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL == (
        Configuration.FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL
    )
    assert bodies.FLAG_BODY_MISSING == Configuration.FLAG_BODY_MISSING
    assert bodies.FLAG_JUMP == Configuration.FLAG_JUMP


def test_default_body_names_from_description():
    bm = BodyMap.from_description(load_description("3dsr"))
    assert bm.platform == "platform"
    assert bm.legs == (("leg1_link",), ("leg2_link",), ("leg3_link",))
    assert bm.drones == ("drone1", "drone2", "drone3")
    bm2 = BodyMap.from_description(load_description("3dsr"), {"drone2": "cf_7", "leg1_link": ""})
    assert bm2.drones[1] == "cf_7" and bm2.legs[0] == (None,)
    with pytest.raises(ValueError, match="unknown robot part"):
        BodyMap.from_description(load_description("3dsr"), {"drone9": "x"})


def test_round_trip_all_bodies_random_configurations(solver):
    """q -> body poses (Pinocchio) -> q, for random configurations; 3-DSR legs are solved from the
    leg bodies' orientation, the 6-DUS's universal legs from their tips (Newton)."""
    m = solver.model
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = m.random_configuration(rng, spread_rad=0.3, spread_m=0.5)
        poses = solver.body_poses(q)
        res = solver.solve(poses, m.nominal_configuration())
        assert res.q is not None, res.message
        assert res.missing == []
        assert np.max(_err(m, q, res.q)) < 1e-6
        expected = "bodies" if m.description.name == "3dsr" else "tip"
        assert res.leg_sources == [expected] * m.n
        assert np.all(np.linalg.eigvalsh(res.covariance) > 0)


def test_direct_geometric_path_from_drones_only(solver):
    """Only platform + drones tracked: joints from the direct geometric model (platform known);
    only the drones tracked: the full direct geometric model recovers the platform too."""
    m = solver.model
    rng = np.random.default_rng(2)
    bm = solver.body_map
    for _ in range(10):
        q = m.random_configuration(rng, spread_rad=0.2, spread_m=0.3)
        poses = solver.body_poses(q)
        for leg in bm.legs:
            for b in leg:
                poses.pop(b)
        guess = m.integrate(q, rng.normal(0, 0.03, m.n_q), 1.0)
        res = solver.solve(poses, guess)
        assert res.q is not None, res.message
        assert res.flags & bodies.FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL
        assert res.flags & bodies.FLAG_BODY_MISSING
        assert res.leg_sources == ["drone"] * m.n
        assert np.max(_err(m, q, res.q)) < 1e-6
        poses.pop(bm.platform)
        res = solver.solve(poses, guess)
        assert res.q is not None, res.message
        assert res.leg_sources == ["dgm_full"] * m.n
        assert np.max(_err(m, q, res.q)) < 1e-6


def test_noisy_drone_positions_give_consistent_covariance():
    """With 1 mm noise on the drone positions the leg angles are off by about the predicted
    sigma (the residual is not zero: a revolute leg over-determines its tip)."""
    m = FprModel(load_description("3dsr"))
    s = ConfigurationSolver(m, sigma_position_m=1e-3, fit_platform_and_drones=False)
    rng = np.random.default_rng(3)
    q = m.nominal_configuration()
    errs, sig = [], []
    for _ in range(200):
        poses = s.body_poses(q)
        for leg in s.body_map.legs:
            poses.pop(leg[0])
        for d in s.body_map.drones:
            poses[d] = BodyPose(poses[d].position_m + rng.normal(0, 1e-3, 3), poses[d].quat_xyzw)
        res = s.solve(poses, q)
        assert res.q is not None
        errs.append(res.q[7:] - q[7:])
        sig.append(np.sqrt(np.diag(res.covariance)[6:]))
    ratio = np.std(np.array(errs), axis=0) / np.mean(np.array(sig), axis=0)
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio


def test_fit_recovers_q_exactly_from_exact_poses(fit_solver):
    """No noise: from far away (the direct solution, exact here, then the step) the fit gives
    q back; from 1 mrad away (the one-step path) within its second-order error, below 2 % of
    the fit's sigma (~1 mrad)."""
    s = fit_solver
    m = s.model
    rng = np.random.default_rng(11)
    for _ in range(10):
        q = m.random_configuration(rng, spread_rad=0.3, spread_m=0.5)
        poses = s.body_poses(q)
        near = s.solve(poses, m.integrate(q, rng.normal(0, 1e-3, m.n_q), 1.0))
        far = s.solve(poses, m.nominal_configuration())
        for res, tol in ((near, 0.02), (far, 1e-4)):
            assert res.q is not None and res.refined, res.message
            assert res.leg_sources == ["fit"] * m.n
            assert np.max(_err(m, q, res.q) / np.sqrt(np.diag(res.covariance))) < tol
            assert not res.flags & bodies.FLAG_BODY_MISSING


def test_fit_takes_a_negated_platform_quaternion_as_the_same_rotation():
    """MOCAP may send h or -h (QTM's matrix converted either way): the fit's rotation residual
    takes the short way, so both give the same q."""
    m = FprModel(load_description("3dsr"))
    s = ConfigurationSolver(m)
    q = m.random_configuration(np.random.default_rng(14), spread_rad=0.2, spread_m=0.3)
    poses = s.body_poses(q)
    p = poses[s.body_map.platform]
    poses[s.body_map.platform] = BodyPose(p.position_m, -p.quat_xyzw)
    res = s.solve(poses, q)
    assert res.refined and np.max(_err(m, q, res.q)) < 1e-9


def test_fit_step_lands_on_the_converged_weighted_least_squares(fit_solver):
    """Noisy frames along a motion, each solved from the last one: solve()'s single step with
    a gain cached over up to 0.01 of motion is within 5 % of a sigma of fit_converged'
    Gauss-Newton to convergence (measured: 3-DSR 4 %, 6-DUS, whose guesses are too far for
    one step and go through the direct solution and two steps, 0.2 %)."""
    s = fit_solver
    m = s.model
    rng = np.random.default_rng(12)
    qa = m.random_configuration(rng, spread_rad=0.2, spread_m=0.3)
    dv = m.difference(qa, m.random_configuration(rng, spread_rad=0.2, spread_m=0.3))
    q_last = qa
    worst = 0.0
    for k in range(60):
        q = m.integrate(qa, dv, k / 600.0)  # ~0.3 rad in 10 s of 200 Hz frames
        poses = noisy_body_poses(s.body_poses(q), rng)
        res = s.solve(poses, q_last)
        assert res.q is not None and res.refined
        ref_q, ref_cov, ref_rms = s.fit_converged(poses, q)
        assert ref_rms < 3.0
        sig = np.sqrt(np.diag(ref_cov))
        worst = max(worst, float(np.max(np.abs(m.difference(ref_q, res.q)) / sig)))
        q_last = res.q
    assert worst < 0.05, worst


def test_fit_covariance_is_the_information_of_the_bodies_and_matches_the_scatter():
    """3-DSR at a non-nominal configuration. (1) The fit's covariance equals the inverse of the
    information of the platform pose and the drone positions, built here by finite differences
    of body_poses (an independent path: MOCAP poses, not the solver's Jacobian). (2) Over 400
    noisy frames the errors' spread matches it within 15 %. (3) The orientation and the legs are
    at least 4x less noisy than from the platform and leg bodies alone."""
    m = FprModel(load_description("3dsr"))
    s = ConfigurationSolver(m)
    direct = ConfigurationSolver(m, fit_platform_and_drones=False)
    rng = np.random.default_rng(13)
    q = m.integrate(m.nominal_configuration(), rng.uniform(-0.2, 0.2, m.n_q), 1.0)
    poses = s.body_poses(q)
    names = [s.body_map.platform, *s.body_map.drones]

    def meas(qq):
        pp = s.body_poses(qq)
        plat = pp[names[0]]
        dh = quat.hamilton(plat.quat_xyzw, quat.conjugate(poses[names[0]].quat_xyzw))
        parts = [plat.position_m / s.sigma_p, quat.log_map(dh) / s.sigma_r]
        parts += [pp[d].position_m / s.sigma_p for d in names[1:]]
        return np.concatenate(parts)

    eps = 1e-6
    H = np.column_stack(
        [
            (meas(m.integrate(q, eps * e, 1.0)) - meas(m.integrate(q, -eps * e, 1.0))) / (2 * eps)
            for e in np.eye(m.n_q)
        ]
    )
    cov_fd = np.linalg.inv(H.T @ H)
    res = s.solve(poses, q)
    assert res.refined
    assert np.allclose(res.covariance, cov_fd, rtol=1e-4, atol=1e-12)

    errs, errs_direct = [], []
    for _ in range(400):
        noisy = noisy_body_poses(poses, rng)
        res = s.solve(noisy, q)
        assert res.refined
        errs.append(m.difference(q, res.q))
        errs_direct.append(m.difference(q, direct.solve(noisy, q).q))
    sd = np.std(errs, axis=0)
    ratio = sd / np.sqrt(np.diag(cov_fd))
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio
    sd_direct = np.std(errs_direct, axis=0)
    assert np.all(sd[3:] * 4 < sd_direct[3:]), (sd[3:], sd_direct[3:])


def test_fit_refuses_a_body_that_disagrees_with_the_others():
    """A drone body 5 cm off (swapped, mis-defined): the fit's residual (4.5 sigma per
    redundant degree) is above fit_max_rms_sigma, so the frame keeps the direct solution,
    whatever the guess; honest noise is not refused (the scatter test: every frame refined)."""
    m = FprModel(load_description("3dsr"))
    s = ConfigurationSolver(m)
    direct = ConfigurationSolver(m, fit_platform_and_drones=False)
    q = m.nominal_configuration()
    poses = s.body_poses(q)
    d2 = s.body_map.drones[1]
    poses[d2] = BodyPose(poses[d2].position_m + np.array([0.05, 0.0, 0.0]), quat.IDENTITY_XYZW)
    for guess in (q, m.integrate(q, np.full(m.n_q, 0.1), 1.0)):
        res = s.solve(poses, guess)
        assert res.q is not None and not res.refined
        assert res.leg_sources == ["bodies"] * m.n
        assert np.array_equal(res.q, direct.solve(poses, guess).q)


def test_missing_leg_and_drone_is_reported_not_raised():
    m = FprModel(load_description("3dsr"))
    s = ConfigurationSolver(m)
    poses = s.body_poses(m.nominal_configuration())
    poses.pop("leg2_link")
    poses.pop("drone2")
    res = s.solve(poses, m.nominal_configuration())
    assert res.q is None and "leg2" in res.message
    assert set(res.missing) == {"leg2_link", "drone2"}
    # platform missing and one drone missing: not observable
    poses = s.body_poses(m.nominal_configuration())
    poses.pop("platform")
    poses.pop("drone1")
    res = s.solve(poses, m.nominal_configuration())
    assert res.q is None and "not observable" in res.message


def test_check_pose():
    p, r = check_pose(np.array([1.0, 2, 3]), np.array([0, 0, 0.0, 1.0000001]))
    assert r is None and abs(np.linalg.norm(p.quat_xyzw) - 1) < 1e-12
    assert check_pose(np.array([np.nan, 0, 0]), quat.IDENTITY_XYZW)[1] == "nan"
    assert check_pose(np.zeros(3), np.array([0, 0, 0, 1.5]))[1] == "non_unit_quaternion"
    assert check_pose(np.zeros(3), np.array([0, 0, 0, np.inf]))[1] == "nan"


def test_sample_gate_reasons():
    m = FprModel(load_description("3dsr"))
    q = m.nominal_configuration()
    g = SampleGate()
    assert g.check(1.0, q).accepted
    assert g.check(1.0, q).reason == "duplicate"
    assert g.check(0.99, q).reason == "out_of_order"
    bad = q.copy()
    bad[0] = np.nan
    assert g.check(1.01, bad).reason == "nan"
    bad = q.copy()
    bad[3:7] *= 1.2
    assert g.check(1.01, bad).reason == "non_unit_quaternion"
    ok = g.check(1.005, m.integrate(q, np.r_[0.01, 0, 0, np.zeros(6)], 1.0))
    assert ok.accepted and ok.flags == 0
    far = g.check(1.010, m.integrate(q, np.r_[0.5, 0, 0, np.zeros(6)], 1.0))
    assert far.accepted and far.flags == bodies.FLAG_JUMP and far.reason == "jump"
    spin = g.check(1.015, m.integrate(q, np.r_[0.5, 0, 0, 0, 0, math.radians(30), np.zeros(3)], 1))
    assert spin.flags == bodies.FLAG_JUMP
    assert g.counts == {
        "duplicate": 1,
        "out_of_order": 1,
        "nan": 1,
        "non_unit_quaternion": 1,
        "jump": 2,
    }
    assert g.accepted == 4
