"""Emulated PX4: attitude step response, thrust saturation, motor lag, offboard state machine,
and reproducibility of seeded realism."""

import math
from dataclasses import replace

import numpy as np
import pytest

from fpr_mavlink_bridge import px4
from fpr_model import quaternion as quat
from fpr_model.description import load_description
from fpr_sim.autopilot import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    ConfigError,
    OffboardConfig,
    Px4StateMachine,
    Setpoint,
)
from fpr_sim.core import SimConfig, Simulator, hover_commands
from fpr_sim.realism import RealismProfile, load_realism

DESC = load_description("3dsr")


def _hovering(sim: Simulator, settle_s: float = 0.25):
    q0 = sim.fpr.nominal_configuration()
    cmds = hover_commands(sim.fpr, q0)
    sim.reset(q0, [a for _, a in cmds], on_stand=False)
    _fly(sim, cmds, settle_s)
    return cmds


def _fly(sim, cmds, duration_s, override=None):
    for _ in range(round(duration_s / sim.cfg.control_period_s)):
        for i, (t, a) in enumerate(cmds):
            if override is not None and i in override:
                t, a = override[i]
            sim.set_command(i, t, a)
        sim.step_control_period()


@pytest.mark.parametrize("roll_p", [6.5, 4.0])
def test_attitude_step_settles_with_the_configured_time_constant(roll_p):
    cfg = SimConfig()
    cfg = replace(cfg, gains=replace(cfg.gains, roll_p=roll_p))
    sim = Simulator(DESC, cfg)
    cmds = _hovering(sim)
    tau = 1.0 / roll_p
    e0 = math.radians(10.0)
    target = quat.hamilton(cmds[0][1], quat.exp_map([e0, 0.0, 0.0]))  # 10 deg about body x
    t0 = sim.time_s
    err = []
    for _ in range(round(6 * tau / cfg.control_period_s)):
        _fly(sim, cmds, cfg.control_period_s, {0: (cmds[0][0], target)})
        q = sim.drone_states()[0].quat_xyzw
        e = float(np.linalg.norm(quat.log_map(quat.hamilton(quat.conjugate(q), target))))
        err.append((sim.time_s - t0, e))
    t = np.array([x for x, _ in err])
    e = np.array([y for _, y in err]) / e0
    # 63 % of the step reached within +-25 % of the configured time constant
    t63 = t[np.argmax(e <= math.exp(-1.0))]
    assert 0.75 * tau <= t63 <= 1.25 * tau, (t63, tau)
    # settled: within 2 % of the step from 4 tau on, no overshoot beyond 2 %
    assert np.all(e[t >= 4 * tau] < 0.02)
    assert e.min() > -1e-9


def test_thrust_saturates_at_the_limit_with_motor_lag():
    prof = RealismProfile(name="t", thrust_limit_n=15.0, motor_time_constant_s=0.03)
    sim = Simulator(DESC, profile=prof)
    cmds = _hovering(sim, 0.3)
    hover = cmds[0][0]
    assert sim.drone_states()[0].thrust_n == pytest.approx(hover, rel=1e-3)
    # step to 30 N (the curve's 18 N max, then the 15 N motor limit): lag, then the limit
    thrusts = []
    for _ in range(40):
        _fly(sim, cmds, 0.005, {0: (30.0, cmds[0][1])})
        thrusts.append(sim.drone_states()[0].thrust_n)
    tau_m = 0.03
    k = round(tau_m / 0.005) - 1  # sample at t = tau_m
    expected = 15.0 - (15.0 - hover) * math.exp(-1.0)
    # the 250 Hz inner loop latches the new command up to one tick (4 ms) late
    assert thrusts[k] == pytest.approx(expected, abs=0.35 * (15.0 - hover))
    assert max(thrusts) <= 15.0 + 1e-9
    assert thrusts[-1] == pytest.approx(15.0, abs=0.05)


def test_thrust_saturates_at_the_curve_maximum_in_the_ideal_profile():
    sim = Simulator(DESC)
    cmds = _hovering(sim, 0.05)
    _fly(sim, cmds, 0.05, {1: (100.0, cmds[1][1])})
    t = sim.drone_states()[1].thrust_n
    # the lower of the curve's u = 1 thrust and the description's max_thrust_n (motor limit)
    limit = min(sim.cfg.thrust_curve.max_thrust_n, DESC.drones[1].max_thrust_n)
    assert t == pytest.approx(limit, rel=1e-9)
    assert t == pytest.approx(18.0, abs=0.01)


def test_nan_command_never_reaches_the_drone():
    sim = Simulator(DESC)
    cmds = _hovering(sim, 0.05)
    assert not sim.set_command(0, math.nan, cmds[0][1])
    assert not sim.set_command(0, 10.0, (0.0, 0.0, 0.0, 2.0))
    assert sim.px4[0].rejected_setpoints == 2
    assert sim.px4[0].last_setpoint.thrust_normalized == pytest.approx(
        sim.cfg.thrust_curve.normalized_from_newtons(cmds[0][0])[0]
    )


def test_offboard_state_machine():
    cfg = OffboardConfig(com_of_loss_t_s=1.0, offboard_min_stream_s=0.5, failsafe_action="land")
    sm = Px4StateMachine(cfg)
    # no set-points yet: refused as PX4's arming checks refuse, with the reason
    assert sm.command_arm(0.0, True) == MAV_RESULT_TEMPORARILY_REJECTED
    assert sm.last_reason == "No offboard signal"
    assert sm.command_set_mode(0.0, px4.MAIN_MODE_OFFBOARD) == MAV_RESULT_TEMPORARILY_REJECTED
    sp = Setpoint(0.6, (0.0, 0.0, 0.0, 1.0))
    for k in range(5):
        sm.on_setpoint(k * 0.1, sp)
    assert sm.command_set_mode(0.4, px4.MAIN_MODE_OFFBOARD) == MAV_RESULT_TEMPORARILY_REJECTED
    sm.on_setpoint(0.5, sp)
    assert sm.command_arm(0.5, True) == MAV_RESULT_ACCEPTED
    assert sm.command_set_mode(0.5, px4.MAIN_MODE_OFFBOARD) == MAV_RESULT_ACCEPTED
    assert sm.update(1.4) is sp and sm.offboard
    assert sm.update(1.5) is sp  # exactly COM_OF_LOSS_T of silence: not yet
    out = sm.update(1.51)
    assert sm.mode_name == "AUTO.LAND" and not sm.offboard
    assert out.thrust_normalized == pytest.approx(0.54)
    # set-points alone do not bring OFFBOARD back (PX4 needs a new mode switch)
    sm.on_setpoint(1.6, sp)
    assert sm.update(1.6) is not sp and sm.mode_name == "AUTO.LAND"
    hold = Px4StateMachine(OffboardConfig(failsafe_action="hold"))
    for k in range(10):
        hold.on_setpoint(k * 0.1, sp)
    hold.command_arm(0.9, True)
    hold.command_set_mode(0.9, px4.MAIN_MODE_OFFBOARD)
    assert hold.update(3.0).thrust_normalized == pytest.approx(0.6)
    assert hold.mode_name == "AUTO.LOITER"


def test_commanded_land_lands_at_once_instead_of_holding_the_last_setpoint():
    """DO_SET_MODE AUTO.LAND while flying OFFBOARD on a live stream: AUTO.LAND from that moment
    (not after COM_OF_LOSS_T on the last set-point), level at the last heading, the land thrust
    fraction of the last thrust; the stream still coming does not bring OFFBOARD back. Disarmed,
    it only sets the mode."""
    cfg = OffboardConfig(com_of_loss_t_s=1.0, offboard_min_stream_s=0.5, land_thrust_fraction=0.9)
    sm = Px4StateMachine(cfg)
    half = math.radians(40.0) / 2.0  # 40 deg of heading, tilted 10 deg about x
    yaw_q = np.array([0.0, 0.0, math.sin(half), math.cos(half)])
    tilt = np.array([math.sin(math.radians(5.0)), 0.0, 0.0, math.cos(math.radians(5.0))])
    q = tuple(float(x) for x in quat.hamilton(yaw_q, tilt))
    sp = Setpoint(0.95, q)  # near full thrust, as after a saturation
    for k in range(7):
        sm.on_setpoint(k * 0.1, sp)
    assert sm.command_arm(0.6, True) == MAV_RESULT_ACCEPTED
    assert sm.command_set_mode(0.6, px4.MAIN_MODE_OFFBOARD) == MAV_RESULT_ACCEPTED
    assert sm.update(0.65) is sp
    land = (px4.MAIN_MODE_AUTO, px4.AUTO_SUB_MODE_LAND)
    assert sm.command_set_mode(0.7, *land) == MAV_RESULT_ACCEPTED
    sm.on_setpoint(0.7, sp)  # the stream is alive: the failsafe alone would not fire before 1.7 s
    out = sm.update(0.705)
    assert sm.mode_name == "AUTO.LAND" and sm.landing and not sm.offboard
    assert out is not sp and out.thrust_normalized == pytest.approx(0.95 * 0.9)
    np.testing.assert_allclose(out.attitude_xyzw, yaw_q, atol=1e-12)
    assert sm.command_set_mode(0.8, *land) == MAV_RESULT_ACCEPTED  # again: nothing changes
    assert sm.update(0.8) is out
    idle = Px4StateMachine(cfg)
    assert idle.command_set_mode(0.0, *land) == MAV_RESULT_ACCEPTED
    assert idle.mode_name == "AUTO.LAND" and not idle.landing and idle.update(0.1) is None


def _paper_run(seed: int) -> np.ndarray:
    sim = Simulator(DESC, profile=load_realism("paper"), seed=seed)
    q0 = sim.fpr.nominal_configuration()
    cmds = hover_commands(sim.fpr, q0)
    sim.reset(q0, [a for _, a in cmds], on_stand=False)
    traj = []
    for _ in range(60):
        _fly(sim, cmds, 0.005)
        traj.append(np.concatenate([sim.configuration(), sim.velocity()]))
        traj.extend(
            np.concatenate([[s.stamp_s], s.position_m, s.quat_xyzw]) for s in sim.pop_mocap()
        )
    return np.array([np.pad(x, (0, 20 - len(x))) for x in traj])


def test_seeded_realism_is_reproducible():
    a, b, c = _paper_run(7), _paper_run(7), _paper_run(8)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or np.abs(a - c).max() > 1e-6


def test_paper_profile_perturbs_masses_and_com():
    sim = Simulator(DESC, profile=load_realism("paper"), seed=1)
    nominal = Simulator(DESC)
    ratio = sim.model.body_mass[1:] / nominal.model.body_mass[1:]
    np.testing.assert_allclose(np.abs(ratio - 1.0), 0.10, atol=1e-12)
    b = sim.layout.drone_bodies[0]
    # CoM 2 cm below the spherical-joint centre, in the drone's frame
    np.testing.assert_allclose(np.linalg.norm(sim.model.body_ipos[b]), 0.02, atol=1e-12)


def test_inlined_update_matches_the_attitude_law_and_the_mixer():
    """InnerLoop.update (rate_setpoint, the rate PID, mix_motors on floats): on random
    non-identity attitudes, rates and saturating thrusts it gives exactly what the two give."""
    from fpr_mavlink_bridge.thrust_curve import ThrustCurve
    from fpr_sim.autopilot import InnerLoop, InnerLoopGains

    curve = ThrustCurve(hover_thrust_n=10.3, hover_thrust_normalized=0.6, mdl_fac=0.3)
    loop = InnerLoop(InnerLoopGains(), curve, 0.17)
    rng = np.random.default_rng(4)
    saturated = 0
    for k in range(300):
        q = quat.normalized(rng.normal(size=4))
        q_sp = quat.normalized(rng.normal(size=4))
        om = tuple(float(x) for x in rng.normal(scale=3.0, size=3))
        thrust = float(rng.uniform(-0.2, 1.2))
        sp = Setpoint(thrust, tuple(float(x) for x in q_sp))
        want_rates = loop.rate_setpoint(tuple(q), sp.attitude_xyzw)
        motors = loop.update(sp, tuple(float(x) for x in q), om, 0.004)
        assert loop.rate_sp == pytest.approx(want_rates, abs=1e-12)
        want = loop.mix_motors(thrust, *loop.torque_normalized)
        assert motors == pytest.approx(want, abs=1e-12)
        saturated += any(m in (0.0, loop.motor_max_n) for m in motors)
        if k % 50 == 0:
            loop.reset()
    assert saturated > 10  # the desaturation branches were exercised


def test_vectorised_mocap_rotation_noise_matches_the_scalar_quaternion_algebra():
    """MocapChannel turns each true attitude by a small world-frame rotation vector with
    noisy_attitudes; the reference is quaternion.exp_map (Pinocchio's exp3) and hamilton."""
    from fpr_sim.realism import noisy_attitudes

    rng = np.random.default_rng(8)
    q = np.array([quat.normalized(rng.normal(size=4)) for _ in range(7)])
    rv = rng.normal(scale=0.3, size=(7, 3))
    rv[0] = 0.0  # the zero rotation is exact
    got = noisy_attitudes(rv, q)
    for k in range(7):
        want = quat.normalized(quat.hamilton(quat.exp_map(rv[k]), q[k]))
        np.testing.assert_allclose(got[k], want, atol=1e-12)
    np.testing.assert_allclose(got[0], q[0], atol=1e-15)


def test_prop_wash_pushes_only_the_drone_under_the_rotor_disc():
    from fpr_sim.realism import prop_wash_forces

    axis = np.array([0.0, np.sin(0.2), np.cos(0.2)])  # drone 0 tilted about x
    pos = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [2.0, 0.0, 0.0]])
    pos[1] -= 0.3 * axis  # straight below drone 0's disc, 0.3 m along its axis
    f = prop_wash_forces(pos, np.array([axis, axis, axis]), np.array([10.0, 10.0, 10.0]),
                         np.array([0.3, 0.3, 0.3]), 0.2, 0.5)  # fmt: skip
    np.testing.assert_allclose(f[1], -axis * 0.2 * 10.0 * np.exp(-0.3 / 0.5), atol=1e-12)
    np.testing.assert_allclose(f[0], 0.0)  # drone 1 is below drone 0, not above
    np.testing.assert_allclose(f[2], 0.0)  # outside every disc


def test_land_thrust_follows_the_descent_rate():
    sm = Px4StateMachine(OffboardConfig(land_speed_m_s=0.7, land_speed_gain_s_m=1.0))
    assert sm.land_thrust(0.5, -0.7) == pytest.approx(0.5)  # at the descent rate: as held
    assert sm.land_thrust(0.5, 0.0) == pytest.approx(0.5 * 0.5)  # hovering: less (at most half)
    assert sm.land_thrust(0.5, -1.0) == pytest.approx(0.5 * 1.3)  # too fast: more
    assert sm.land_thrust(0.8, -1.7) == pytest.approx(1.0)  # clamped to full thrust
    assert sm.land_thrust(0.5, 1.0) == pytest.approx(0.25)  # climbing: at most halved
    with pytest.raises(ConfigError, match="land_speed"):
        OffboardConfig(land_speed_m_s=0.0)


def test_land_failsafe_descends_after_a_thrust_peak():
    """The offboard stream stops right after the drones were commanded 15 % above hover (a
    controller's transient, or its reaction to another drone's failsafe): the land failsafe must
    still bring the robot down (0.9 x that last thrust alone is 1.035 x hover: it climbed, seen in
    a CI flight of tests/test_faults.py)."""
    sim = Simulator(DESC)
    cmds = _hovering(sim, 0.2)
    _fly(sim, [(1.15 * t, a) for t, a in cmds], 0.005)
    z, vz = [], []
    t_fs = None
    for _ in range(round(5.0 / sim.cfg.control_period_s)):
        z0 = sim.configuration()[2]
        sim.step_control_period()
        z.append(sim.configuration()[2])
        vz.append((z[-1] - z0) / sim.cfg.control_period_s)
        if t_fs is None and all(p.landing for p in sim.px4):
            t_fs = len(z)
    assert t_fs is not None, "the land failsafe did not fire"
    z, vz = np.array(z), np.array(vz)
    k2 = t_fs + round(1.5 / sim.cfg.control_period_s)
    # from 1.5 s after the failsafe, while still in the air: descending at about the land rate
    air = vz[k2:][z[k2:] > z.min() + 0.02]
    assert air.size > 20 and np.all(air < 0.0), air.max()
    assert -1.0 < float(np.median(air)) < -0.4, np.median(air)
    assert z.max() < z[t_fs] + 0.5 and z[-1] < z[t_fs] - 0.3
    assert vz.min() > -2.5


def _armed_offboard(cfg):
    sm = Px4StateMachine(cfg)
    sp = Setpoint(0.3, (0.0, 0.0, 0.0, 1.0))
    sm.observe_height(0.0, 0.0)
    for k in range(7):
        sm.on_setpoint(k * 0.1, sp)
    assert sm.command_arm(0.6, True) == MAV_RESULT_ACCEPTED
    assert sm.command_set_mode(0.6, px4.MAIN_MODE_OFFBOARD) == MAV_RESULT_ACCEPTED
    return sm, sp


def _taken_off(cfg):
    """_armed_offboard, then 2 s of OFFBOARD set-points while it climbs to 0.78 m: the state
    machine and the time [s] of its last update."""
    sm, _ = _armed_offboard(cfg)
    for k in range(40):
        t = 0.6 + k * 0.05
        sm.on_setpoint(t, Setpoint(0.6, (0.0, 0.0, 0.0, 1.0)))
        sm.observe_height(t, 0.02 * k)
        sm.update(t)
    return sm, t


def test_parity_with_px4_disarms_and_modes():
    """What PX4 SITL does (issue 27): disarmed COM_DISARM_PRFLT after arming without a take-off;
    an in-air disarm DENIED unless forced (Commander::disarm, 'Disarming denied: not landed');
    after a landing's disarm the mode is OFFBOARD again; the default offboard-loss failsafe is
    Position mode (COM_OBL_RC_ACT 0), reported POSCTL."""
    cfg = OffboardConfig(com_of_loss_t_s=1.0, offboard_min_stream_s=0.5)
    assert cfg.failsafe_action == "position"
    # never took off: disarmed 10 s after arming
    sm, sp = _armed_offboard(cfg)
    t = 0.6
    while t < 11.0:
        sm.on_setpoint(t, sp)
        sm.observe_height(t, 0.0)
        sm.update(t)
        if not sm.armed:
            break
        t += 0.05
    assert not sm.armed and 10.6 < t < 10.7, t
    assert sm.last_reason == "Disarmed by auto preflight disarming"
    # took off: stays armed; disarm in the air refused unless forced
    sm, t = _taken_off(cfg)
    assert sm.armed and sm.taken_off and sm.in_air
    assert sm.command_arm(t, False) == MAV_RESULT_DENIED
    assert sm.last_reason == "Disarming denied: not landed" and sm.armed
    assert sm.command_arm(t, False, forced=True) == MAV_RESULT_ACCEPTED and not sm.armed
    # offboard loss -> POSCTL (blind descent); touch-down; auto-disarm; OFFBOARD again
    sm, t = _taken_off(cfg)
    modes = []
    while t < 12.0 and sm.armed:
        t += 0.05
        sm.observe_height(t, max(0.0, 0.78 - 0.7 * max(0.0, t - 3.6)))
        sm.update(t)
        if not modes or modes[-1][1] != (sm.mode_name, sm.armed):
            modes.append((round(t, 2), (sm.mode_name, sm.armed)))
    names = [m for _, m in modes]
    assert names == [("OFFBOARD", True), ("POSCTL", True), ("OFFBOARD", False)], modes
    assert sm.last_reason == "Disarmed by auto disarm on land"
    # the last set-point at 2.55 s: failsafe after COM_OF_LOSS_T; touch-down at 4.7 s, landed
    # 0.5 s later, disarmed COM_DISARM_LAND (2 s) after that
    assert 3.5 < modes[1][0] < 3.7 and 7.0 < modes[-1][0] < 7.5, modes
