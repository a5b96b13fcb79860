"""Cascade controller core: closed loop against fpr_model's forward dynamics as the plant, the
orientation law, block 3 robustness, and the safety behaviours (saturation, stale, NaN, singular).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpr_controller.blocks import drone_setpoints, error_vector, orientation_error
from fpr_controller.config import ConfigurationError, default_config, make_gains
from fpr_controller.laws.cascade import CascadeController
from fpr_controller.supervisor import (
    MODE_DESCEND,
    MODE_HOLD,
    MODE_IDLE,
    MODE_TRACKING,
    STATE_DESCEND,
    STATE_FINISHED,
    STATE_HOLD,
    STATE_IDLE,
    STATE_TRACKING,
)
from fpr_model import quaternion as quat
from fpr_model.trajectory import Trajectory, Waypoint


def _hover_trajectory(z: float = 2.5, duration: float = 60.0) -> Trajectory:
    j = np.radians([-54.4] * 3)
    p = np.array([0.0, 0.0, z])
    return Trajectory([Waypoint(0.0, p, np.zeros(3), j), Waypoint(duration, p, np.zeros(3), j)])


def _forces(out) -> np.ndarray:
    """World force vectors f_i = thrust_i z_i the drones apply when they track the command."""
    z = np.array([quat.to_matrix(h)[:, 2] for h in out.attitude_xyzw])
    return (out.thrust_n[:, None] * z).reshape(-1)


def simulate(model, ctrl, q0, t_end, *, dt=0.005, lag_s=0.0, v0=None):
    """Plant = FprModel forward dynamics (eq. 23), semi-implicit Euler on the manifold, the
    controller at every step (200 Hz); optional first-order lag on each drone's force vector
    (the inner thrust/attitude loop). Returns times, error norms (position [m], rotation
    delta-eps, joints [rad]) and the last output."""
    q, v = q0.copy(), np.zeros(model.n_q) if v0 is None else v0.copy()
    f = None
    ts, errs, outs = [], [], []
    ctrl.set_state(0.0, q, v)
    ok, _ = ctrl.start(0.0)
    assert ok
    for k in range(int(round(t_end / dt))):
        t = k * dt
        assert ctrl.set_state(t, q, v) is None
        out = ctrl.step(t)
        fc = _forces(out)
        f = fc if f is None or lag_s == 0.0 else f + (fc - f) * (dt / lag_s)
        ev = model.evaluate(q, v)
        v = v + model.forward_dynamics(ev, f) * dt
        q = model.integrate(q, v, dt)
        ts.append(t)
        errs.append(out.error.copy())
        outs.append(out)
    return np.array(ts), np.array(errs), outs, q


# --------------------------------------------------------------------------------- gains
def test_default_gains_are_the_papers(model):
    cfg = default_config(model.n_q)
    np.testing.assert_array_equal(cfg.gains.kp, 7.0)
    np.testing.assert_array_equal(cfg.gains.kd, 5.0)
    np.testing.assert_array_equal(cfg.gains.ki, 1.75)


def test_ki_must_be_below_kp_kd_and_the_error_names_it(model):
    ki = np.full(model.n_q, 1.75)
    ki[4] = 35.0  # = kp kd: not strictly below
    with pytest.raises(ConfigurationError, match=r"ki\[4\].*K_i < K_p K_d"):
        make_gains(model.n_q, ki=ki)
    with pytest.raises(ConfigurationError, match=r"kd\[0\]"):
        make_gains(model.n_q, kd=0.0)
    with pytest.raises(ConfigurationError, match="kp: expected 1 or 9"):
        make_gains(model.n_q, kp=[1.0, 2.0])


# ----------------------------------------------------------------------- orientation law
def test_h_and_minus_h_give_the_same_command(model, table2):
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = model.random_configuration(rng, spread_rad=0.4, spread_m=0.2)
        q[0:3] += [0.0, 0.0, 1.5]
        v = rng.normal(0.0, 0.2, model.n_q)
        qm = q.copy()
        qm[3:7] = -q[3:7]
        outs = []
        for qq in (q, qm):
            c = CascadeController(model, table2, default_config(model.n_q))
            c.start(0.0)
            assert c.set_state(1.0, qq, v) is None
            outs.append(c.step(1.0))
        np.testing.assert_allclose(outs[0].error, outs[1].error, atol=1e-12)
        np.testing.assert_allclose(outs[0].thrust_n, outs[1].thrust_n, atol=1e-9)
        np.testing.assert_allclose(outs[0].attitude_xyzw, outs[1].attitude_xyzw, atol=1e-9)
        hd = quat.exp_map(rng.normal(0, 1, 3))
        np.testing.assert_allclose(
            orientation_error(hd, q[3:7]), orientation_error(hd, -q[3:7]), atol=1e-15
        )


def test_orientation_error_is_eq25_and_half_rotation_vector_for_small_errors():
    h = quat.exp_map(np.array([0.3, -0.2, 0.5]))
    d = np.array([1e-3, -2e-3, 0.5e-3])
    hd = quat.hamilton(quat.exp_map(d), h)  # h_d = exp(d) o h: world-frame error d
    np.testing.assert_allclose(orientation_error(hd, h), quat.delta_epsilon(hd, h))
    np.testing.assert_allclose(orientation_error(hd, h), d / 2, rtol=1e-5)
    q = np.concatenate([[1, 2, 3], h, [0.1]])
    qd = np.concatenate([[1.5, 2, 3], hd, [0.3]])
    np.testing.assert_allclose(error_vector(qd, q)[[0, 6]], [0.5, 0.2])


def _naive_eq33(R: np.ndarray) -> np.ndarray:
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    s = 2.0 * math.sqrt(max(tr + 1.0, 0.0))
    return np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1], tr + 1.0]) / s


@pytest.mark.parametrize("angle", [math.pi - 1e-3, math.pi - 1e-7, math.pi])
def test_eq33_accurate_near_180_deg(angle):
    axis = np.array([0.3, -0.8, 0.52])
    axis /= np.linalg.norm(axis)
    R = quat.to_matrix(quat.exp_map(axis * angle))
    x_d, z = R[:, 0], R[:, 2]
    sp = drone_setpoints(10.0 * z, x_d[None, :], np.array([0.5]), np.array([18.0]))
    np.testing.assert_allclose(quat.to_matrix(sp.attitude_xyzw[0]), R, atol=1e-12)
    assert quat.is_unit(sp.attitude_xyzw[0], 1e-12)
    # the plain eq. 33 loses it there (documented reason for the robust branch)
    with np.errstate(all="ignore"):
        naive = _naive_eq33(R)
    if angle > math.pi - 1e-6:
        assert not np.all(np.isfinite(naive)) or np.abs(quat.to_matrix(naive) - R).max() > 1e-6


def test_block3_degenerate_inputs_never_nan():
    lo, hi = np.full(3, 0.5), np.full(3, 18.0)
    f = np.array([0.0, 0.0, 0.0, 1e-9, 0.0, 0.0, 0.0, 0.0, 9.0])
    x_d = np.array([[1.0, 0, 0], [1.0, 0, 0], [0.0, 0.0, 1.0]])  # drone 3: x_d parallel to z_3
    sp = drone_setpoints(f, x_d, lo, hi)
    assert np.all(np.isfinite(sp.attitude_xyzw)) and np.all(np.isfinite(sp.thrust_n))
    assert sp.degenerate.tolist() == [True, True, True]
    np.testing.assert_allclose(sp.thrust_n, [0.5, 0.5, 9.0])
    assert sp.saturated.tolist() == [True, True, False]
    for h, z in zip(sp.attitude_xyzw, sp.z_world, strict=True):
        R = quat.to_matrix(h)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(R[:, 2], z, atol=1e-12)
    # previous z kept when the force vanishes
    zf = np.array([[0.0, 0.6, 0.8]] * 3)
    sp2 = drone_setpoints(np.zeros(9), x_d, lo, hi, z_fallback=zf)
    np.testing.assert_allclose(sp2.z_world[0], zf[0])
    sp3 = drone_setpoints(np.full(9, np.nan), x_d, lo, hi)
    assert np.all(np.isfinite(sp3.attitude_xyzw)) and np.all(np.isfinite(sp3.thrust_n))


@pytest.mark.parametrize("offset_deg", [0.0, 45.0])
def test_heading_offset_from_the_leg(model, table2, offset_deg):
    cfg = default_config(model.n_q, heading_offset_rad=math.radians(offset_deg))
    c = CascadeController(model, table2, cfg)
    q = table2.sample(20.0).q
    c.start(-20.0)  # trajectory time 20 s at now = 0: the robot is on its reference
    c.set_state(0.0, q, np.zeros(model.n_q))
    out = c.step(0.0)
    assert np.abs(out.error).max() < 1e-12
    xi = model.tip_positions(q)
    for i in range(3):
        leg = xi[i] - q[0:3]
        leg[2] = 0.0
        x = quat.to_matrix(out.attitude_xyzw[i])[:, 0]
        x[2] = 0.0
        cosang = leg @ x / np.linalg.norm(leg) / np.linalg.norm(x)
        assert math.degrees(math.acos(min(cosang, 1.0))) == pytest.approx(offset_deg, abs=1.0)
        # X-quad arms at x +- 45, +- 135 deg: with the default none is within 40 deg of the leg
        if offset_deg == 0.0:
            ang_x = math.atan2(x[1], x[0])
            ang_leg = math.atan2(-leg[1], -leg[0])  # the leg runs from the drone to the platform
            for arm in (45, 135, -45, -135):
                d = (math.degrees(ang_x) + arm - math.degrees(ang_leg) + 180) % 360 - 180
                assert abs(d) >= 40.0


# ----------------------------------------------------------------------------- closed loop
def test_closed_loop_pd_converges_exponentially(model):
    tr = _hover_trajectory()
    cfg = default_config(model.n_q, gains=make_gains(model.n_q, ki=0.0))
    c = CascadeController(model, tr, cfg)
    q0 = tr.sample(0.0).q
    dq = np.array([0.15, -0.1, 0.2, 0.1, -0.08, 0.15, 0.1, -0.1, 0.05])
    ts, errs, outs, _ = simulate(model, c, model.integrate(q0, dq, 1.0), 8.0)
    lin = np.linalg.norm(errs[:, [0, 1, 2, 6, 7, 8]], axis=1)  # positions, joints
    rot = np.linalg.norm(errs[:, 3:6], axis=1)  # delta-epsilon
    assert lin[0] > 0.2 and rot[0] > 0.05
    late = ts >= 1.0
    # positions/joints: s^2 + 5 s + 7, poles -2.5 +- 0.87j -> envelope exp(-2.5 t) (allow 2.0)
    assert np.all(lin[late] <= 3.0 * lin[0] * np.exp(-2.0 * ts[late]))
    # orientation: delta-eps is half the rotation vector, so the loop is s^2 + 5 s + 7/2,
    # poles -0.84 and -4.16 -> envelope exp(-0.84 t) (allow 0.75)
    assert np.all(rot[late] <= 3.0 * rot[0] * np.exp(-0.75 * ts[late]))
    # and not faster than the linear prediction either: it is the model, not luck
    assert rot[-1] > 0.1 * rot[0] * np.exp(-0.85 * ts[-1])
    assert lin[-1] < 1e-5 * lin[0]
    assert not any(o.saturated.any() for o in outs)


def test_closed_loop_pid_converges_and_integral_stays_bounded(model):
    tr = _hover_trajectory()
    c = CascadeController(model, tr, default_config(model.n_q))
    q0 = tr.sample(0.0).q
    dq = np.array([0.1, 0.1, -0.15, 0.05, 0.05, -0.1, -0.05, 0.05, 0.08])
    ts, errs, outs, _ = simulate(model, c, model.integrate(q0, dq, 1.0), 40.0)
    en = np.linalg.norm(errs, axis=1)
    # slowest poles: s^3 + 5 s^2 + 7 s + 1.75 -> -0.317; orientation (gains halved by
    # delta-eps) s^3 + 5 s^2 + 3.5 s + 0.875 -> -0.39 +- 0.23j
    late = ts >= 5.0
    assert np.all(en[late] <= 3.0 * en[0] * np.exp(-0.25 * ts[late]))
    assert en[-1] < 1e-3 * en[0]
    assert np.all(np.abs(outs[-1].integral) <= 0.3 + 1e-12)


@pytest.mark.parametrize("lag_s", [0.02, 0.05])
def test_table2_with_inner_loop_lag_is_stable_and_tracks(model, table2, lag_s):
    c = CascadeController(model, table2, default_config(model.n_q))
    ts, errs, outs, q_end = simulate(model, c, table2.sample(0.0).q, 80.0, lag_s=lag_s)
    pos = np.abs(errs[:, 0:3]).max()
    rot_deg = math.degrees(2.0 * np.abs(errs[:, 3:6]).max())
    legs_deg = math.degrees(np.abs(errs[:, 6:]).max())
    assert pos < 0.03, pos
    assert rot_deg < 2.0, rot_deg
    assert legs_deg < 2.0, legs_deg
    assert not any(o.saturated.any() for o in outs)
    assert np.abs(model.difference(q_end, table2.sample(80.0).q)).max() < 0.01
    assert outs[-1].state in (STATE_TRACKING, STATE_FINISHED)


# ----------------------------------------------------------------------------- safety
def _tracking_controller(model, table2, **over):
    c = CascadeController(model, table2, default_config(model.n_q, **over))
    q = table2.sample(15.0).q
    assert c.set_state(0.0, q, np.zeros(model.n_q)) is None
    c.start(-15.0)  # on the reference at now = 0 (hovering at 2.5 m)
    return c, q


def test_idle_output_and_start_only_from_idle(model, table2):
    c = CascadeController(model, table2, default_config(model.n_q))
    out = c.step(0.0)
    assert out.state == STATE_IDLE and out.mode == MODE_IDLE
    np.testing.assert_allclose(out.thrust_n, model.min_thrust_n)
    hover = model.hover_forces(table2.sample(0.0).q).reshape(3, 3)
    for h, f in zip(out.attitude_xyzw, hover, strict=True):
        np.testing.assert_allclose(quat.to_matrix(h)[:, 2], f / np.linalg.norm(f), atol=1e-12)
    assert c.start(1.0)[0]
    ok, msg = c.start(2.0)
    assert not ok and "TRACKING" in msg


def test_a_start_at_a_later_time_holds_the_first_sample_until_then(model, table2):
    """start(now, at_s): the trajectory clock runs from at_s, not from the request."""
    c = CascadeController(model, table2, default_config(model.n_q))
    q0 = table2.sample(0.0).q
    assert c.set_state(5.0, q0, np.zeros(model.n_q)) is None
    ok, msg = c.start(5.0, at_s=7.5)
    assert ok and "starts at t = 7.500 s" in msg
    assert c.set_state(6.0, q0, np.zeros(model.n_q)) is None
    out = c.step(6.0)
    assert out.state == STATE_TRACKING and out.trajectory_time_s == 0.0
    np.testing.assert_allclose(out.reference.q, q0)
    assert c.trajectory_time(7.5) == 0.0
    assert c.trajectory_time(10.0) == pytest.approx(2.5)
    # a start time already past starts at the request, as without one
    c2 = CascadeController(model, table2, default_config(model.n_q))
    assert c2.start(5.0, at_s=3.0) == (True, f"trajectory {table2.name!r} started")
    assert c2.trajectory_time(6.0) == pytest.approx(1.0)
    c3 = CascadeController(model, table2, default_config(model.n_q))
    ok, msg = c3.start(5.0, at_s=float("nan"))
    assert not ok and "not finite" in msg and c3.state == STATE_IDLE


def test_saturation_clamps_keeps_direction_flags_and_freezes_integral(model, table2):
    c, q = _tracking_controller(model, table2)
    q_low = q.copy()
    q_low[2] -= 3.0  # 3 m below the reference: PD asks for far more than 18 N
    c.set_state(0.0, q_low, np.zeros(model.n_q))
    out = c.step(0.0)
    assert out.saturated.all()
    np.testing.assert_allclose(out.thrust_n, model.max_thrust_n)
    for i in range(3):
        fi = out.alpha_f[3 * i : 3 * i + 3]
        np.testing.assert_allclose(
            quat.to_matrix(out.attitude_xyzw[i])[:, 2], fi / np.linalg.norm(fi), atol=1e-12
        )
    assert "thrust saturated" in out.message and "drone1" in out.message
    i_before = out.integral.copy()
    c.set_state(0.01, q_low, np.zeros(model.n_q))
    out2 = c.step(0.01)
    np.testing.assert_array_equal(out2.integral, i_before)  # conditional integration
    assert out2.state == STATE_TRACKING and out2.mode == MODE_TRACKING


def test_stale_state_hold_then_descend_then_minimum(model, table2):
    c, q = _tracking_controller(model, table2, hold_after_s=0.1, descend_after_s=1.0)
    out = c.step(0.05)
    assert out.state == STATE_TRACKING
    last_att = out.attitude_xyzw.copy()
    out = c.step(0.2)
    assert out.state == STATE_HOLD and out.mode == MODE_HOLD
    assert "stale state" in out.message
    f_hover = model.hover_forces(q).reshape(3, 3)
    hover = np.linalg.norm(f_hover, axis=1)
    np.testing.assert_allclose(out.thrust_n, hover)
    # the hover forces' directions (static equilibrium), not the last command's attitudes
    for k in range(3):
        z_k = quat.to_matrix(out.attitude_xyzw[k])[:, 2]
        np.testing.assert_allclose(z_k, f_hover[k] / hover[k], atol=1e-9)
    assert not np.allclose(out.attitude_xyzw, last_att)
    # fresh state: back to tracking
    c.set_state(0.5, q, np.zeros(model.n_q))
    assert c.step(0.5).state == STATE_TRACKING
    # stale again for longer than descend_after_s
    assert c.step(0.7).state == STATE_HOLD
    out = c.step(1.75)
    assert out.state == STATE_DESCEND and out.mode == MODE_DESCEND
    assert np.all(out.thrust_n < hover)  # accelerating down
    t_acc = 0.3 / 0.5
    np.testing.assert_allclose(c.step(1.75 + t_acc + 0.1).thrust_n, hover)  # constant speed
    # 1.7 m to the ground (2.5 -> 0.8) at 0.3 m/s: minimum thrust after touchdown + 1 s
    out = c.step(1.75 + 10.0)
    np.testing.assert_allclose(out.thrust_n, model.min_thrust_n)
    assert "landed" in out.message
    # latched: a fresh state does not resume tracking by itself
    c.set_state(12.0, q, np.zeros(model.n_q))
    assert c.step(12.0).state == STATE_DESCEND
    c.reset()
    assert c.step(13.0).state == STATE_IDLE


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda q, v: q.__setitem__(2, np.nan), "NaN"),
        (lambda q, v: v.__setitem__(4, np.inf), "v_q contains NaN or Inf"),
        (lambda q, v: q.__setitem__(slice(3, 7), [0.0, 0.0, 0.0, 1.1]), "quaternion norm"),
    ],
)
def test_invalid_state_rejected_never_reaches_the_drones(model, table2, mutate, match):
    c, q = _tracking_controller(model, table2)
    good = c.step(0.01)
    bad_q, bad_v = q.copy(), np.zeros(model.n_q)
    mutate(bad_q, bad_v)
    msg = c.set_state(0.02, bad_q, bad_v)
    assert msg is not None and match in msg
    out = c.step(0.02)
    assert match in out.message and "rejected" in out.message
    assert np.all(np.isfinite(out.thrust_n)) and np.all(np.isfinite(out.attitude_xyzw))
    np.testing.assert_allclose(out.thrust_n, good.thrust_n, rtol=1e-6)  # same last valid state
    # only bad states from now on: it ages into HOLD
    for t in (0.05, 0.1, 0.15):
        c.set_state(t, bad_q, bad_v)
        out = c.step(t)
    assert out.state == STATE_HOLD


def test_stale_flag_from_estimator_is_not_flown(model, table2):
    c, q = _tracking_controller(model, table2)
    assert "stale" in c.set_state(0.5, q, np.zeros(model.n_q), stale=True)
    assert c.step(0.5).state == STATE_HOLD


def test_singular_jacobian_guard(model, table2):
    # cond(J) is 5.7-7.0 along Table 2: a limit of 3 makes every configuration "singular"
    c, q = _tracking_controller(model, table2, max_cond=3.0)
    out = c.step(0.0)
    assert out.state == STATE_HOLD and out.mode == MODE_HOLD
    assert "singular J" in out.message and out.cond_j > 3.0
    assert np.all(np.isfinite(out.thrust_n))
    # and a truly singular configuration: all legs vertical (q_i = -90 deg) -> J loses rank
    qs = q.copy()
    qs[7:] = -math.pi / 2
    cnd = model.conditioning(qs)
    c2, _ = _tracking_controller(model, table2)
    c2.set_state(0.0, qs, np.zeros(model.n_q))
    out2 = c2.step(0.0)
    if cnd.cond > c2.config.max_cond:
        assert out2.state == STATE_HOLD and "singular J" in out2.message
    else:  # not singular for this robot: the guard must not trigger
        assert out2.state == STATE_TRACKING


def test_stop_holds_the_current_reference(model, table2):
    c, q = _tracking_controller(model, table2)
    c.step(0.0)
    ok, msg = c.stop(2.0)
    assert ok and "17.00" in msg
    c.set_state(30.0, q, np.zeros(model.n_q))
    out = c.step(30.0)
    assert out.state == STATE_FINISHED and out.trajectory_time_s == pytest.approx(17.0)
    np.testing.assert_allclose(out.reference.q, table2.sample(17.0).q)


def test_inlined_formulas_equal_fpr_model(model, table2):
    """The float-inlined eq. 25 and eq. 29 on the fast path equal fpr_model's functions."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        h1, h2 = quat.exp_map(rng.normal(0, 1, 3)), quat.exp_map(rng.normal(0, 1, 3))
        de = quat.delta_epsilon(h1, h2)
        sign = 1.0 if h1 @ h2 >= 0.0 else -1.0
        np.testing.assert_allclose(orientation_error(h1, h2), sign * de, atol=1e-15)
    c = CascadeController(model, table2, default_config(model.n_q))
    q = model.integrate(table2.sample(20.0).q, rng.normal(0, 0.05, model.n_q), 1.0)
    v = rng.normal(0, 0.1, model.n_q)
    c.start(-20.0)
    c.set_state(0.0, q, v)
    out = c.step(0.0)
    ev = model.evaluate(q, v)
    g = c.config.gains
    ref = table2.sample(20.0)
    a = ref.dv + g.kd * (ref.v - v) + g.kp * out.error  # integral is 0 on the first step
    np.testing.assert_allclose(out.alpha_f, model.inverse_dynamics(ev, a), rtol=1e-10)
