"""Whole-robot physics: MJCF generated from each description, free fall, static hover."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from fpr_model.description import config_dir, load_description
from fpr_sim.core import SimulationError, Simulator, hover_commands, load_sim_config

ROBOTS = sorted(p.stem for p in (config_dir() / "robots").glob("*.yaml"))


def _hover(sim: Simulator, q0: np.ndarray) -> list:
    cmds = hover_commands(sim.fpr, q0)
    sim.reset(q0, [a for _, a in cmds], on_stand=False)
    return cmds


def _fly(sim: Simulator, cmds, duration_s: float) -> None:
    for _ in range(round(duration_s / sim.cfg.control_period_s)):
        for i, (thrust, att) in enumerate(cmds):
            sim.set_command(i, thrust, att)
        sim.step_control_period()


def test_config_files_load():
    cfg = load_sim_config("sim.yaml")
    assert cfg.physics_rate_hz == 1000.0
    assert cfg.gains.roll_p == 6.5
    assert cfg.offboard.com_of_loss_t_s == 1.0


@pytest.mark.parametrize("robot", ROBOTS)
def test_mjcf_matches_model_and_steps_one_second(robot):
    desc = load_description(robot)
    sim = Simulator(desc)
    assert Path(desc.source).stem == robot
    # same coordinates: MuJoCo's tip bodies sit where fpr_model's IGM (eq. 2-3) puts them,
    # also away from the nominal configuration
    rng = np.random.default_rng(3)
    for q in (sim.fpr.nominal_configuration(), sim.fpr.random_configuration(rng, 0.2, 0.1)):
        sim.reset(q)
        np.testing.assert_allclose(sim.configuration(), q, atol=1e-12)
        tips = np.array([s.position_m for s in sim.drone_states()])
        np.testing.assert_allclose(tips, sim.fpr.tip_positions(q), atol=1e-9)
        for s in sim.drone_states():
            np.testing.assert_allclose(s.quat_xyzw, [0, 0, 0, 1], atol=1e-9)  # levelled
    q0 = sim.fpr.nominal_configuration()
    cmds = _hover(sim, q0)
    _fly(sim, cmds, 1.0)  # raises SimulationError on any MuJoCo warning
    assert sim.data.warning.number.sum() == 0
    assert np.abs(sim.fpr.difference(q0, sim.configuration())).max() < 1e-3


def test_free_fall_of_the_whole_robot():
    sim = Simulator(load_description("3dsr"))
    q0 = sim.fpr.nominal_configuration()
    sim.reset(q0, on_stand=False)  # disarmed: motors off
    t = 0.3  # before the lowest body (the platform, 0.8 m) reaches the ground
    sim.run(t)
    q = sim.configuration()
    g = sim.desc.gravity_m_s2
    assert q[2] == pytest.approx(q0[2] - 0.5 * g * t * t, abs=2e-3)  # Euler: O(dt) error
    np.testing.assert_allclose(sim.velocity()[2], -g * t, rtol=1e-9)
    # uniform gravity moves every body alike: no rotation, no joint motion
    np.testing.assert_allclose(q[3:], q0[3:], atol=1e-9)
    np.testing.assert_allclose(sim.velocity()[3:], 0.0, atol=1e-9)


def test_hover_with_static_hover_thrusts_stays_put_for_10_s():
    sim = Simulator(load_description("3dsr"))
    q0 = sim.fpr.nominal_configuration()
    cmds = _hover(sim, q0)
    assert all(10.0 < t < 18.0 for t, _ in cmds)
    worst = 0.0
    for _ in range(10):
        _fly(sim, cmds, 1.0)
        worst = max(worst, float(np.abs(sim.fpr.difference(q0, sim.configuration())).max()))
    assert sim.time_s == pytest.approx(10.0)
    assert worst < 1e-6  # metres / radians
    thrusts = [s.thrust_n for s in sim.drone_states()]
    np.testing.assert_allclose(thrusts, [t for t, _ in cmds], rtol=1e-9)


def test_hover_is_not_trivially_stable_with_wrong_thrust():
    # the hover test can fail: 2 % too little thrust and the robot sinks
    sim = Simulator(load_description("3dsr"))
    q0 = sim.fpr.nominal_configuration()
    cmds = [(t * 0.98, a) for t, a in _hover(sim, q0)]
    _fly(sim, cmds, 1.0)
    assert sim.configuration()[2] < q0[2] - 0.05


def test_divergence_raises_instead_of_silent_reset():
    sim = Simulator(load_description("3dsr"))
    sim.reset(on_stand=False)
    sim.data.qvel[0] = np.nan
    with pytest.raises(SimulationError, match="MuJoCo warning"):
        sim.step_control_period()


def test_stand_holds_until_armed_in_offboard():
    sim = Simulator(load_description("3dsr"))
    q0 = sim.fpr.nominal_configuration()
    sim.run(0.2)
    np.testing.assert_array_equal(sim.configuration(), q0)
    assert sim.time_s == pytest.approx(0.2)
    assert sim.on_stand
    for i, (t, a) in enumerate(hover_commands(sim.fpr, q0)):
        sim.set_command(i, t, a)
    sim.step_control_period()
    assert not sim.on_stand


def test_the_ground_stops_a_falling_robot():
    sim = Simulator(load_description("3dsr"))
    sim.reset(on_stand=False)
    sim.run(0.2)
    # high above the ground, collision detection is skipped (a pure speed-up)
    assert sim.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    sim.run(1.8)  # lands (contacts back on near the ground) and comes to rest
    q = sim.configuration()
    low = float(np.min(sim.data.geom_xpos[1:, 2]))
    assert -0.02 < low < 0.1, low
    assert abs(sim.velocity()[2]) < 0.05
    assert q[2] < 0.5


def test_gusts_blow_on_the_stand_so_their_force_is_a_function_of_simulated_time():
    """Two runs of one seed whose stands let go at different times meet the same gust force
    at the same simulated time (the trajectory then meets the same wind on every run)."""
    from fpr_sim.realism import load_realism

    desc = load_description("3dsr")
    forces = []
    for release_s in (0.5, 1.5):
        sim = Simulator(desc, profile=load_realism("paper"), seed=3)
        sim.reset(on_stand=True)  # no commands: disarmed, the stand holds until released
        while sim.time_s < 2.0 - 1e-9:
            if sim.on_stand and sim.time_s >= release_s - 1e-9:
                sim.release_stand()
            sim.step_control_period()
        assert not sim.on_stand and sim.release_time_s == pytest.approx(release_s)
        forces.append(sim.gusts.force.copy())
    assert np.abs(forces[0]).max() > 0.05  # the paper profile's 0.5 N gusts are there
    np.testing.assert_array_equal(forces[0], forces[1])


@pytest.mark.parametrize(
    ("latency_s", "age_periods"), [(0.0, 0), (0.002, 1), (0.005, 1), (0.007, 2)]
)
def test_mocap_frames_are_delivered_at_the_first_boundary_after_exposure_plus_latency(
    latency_s, age_periods
):
    """In flight, a frame exposed at t_k is popped at the first control-period boundary at or
    after t_k + latency: with no latency at t_k itself (before 2026-12-17 it came one period
    late whatever the latency, and 0-5 ms of latency made no difference)."""
    from fpr_sim.realism import RealismProfile

    desc = load_description("3dsr")
    sim = Simulator(desc, profile=RealismProfile(name="lat", mocap_latency_s=latency_s))
    cmds = _hover(sim, sim.fpr.nominal_configuration())
    period = sim.cfg.control_period_s
    ages = []
    for _ in range(20):
        _fly(sim, cmds, period)
        stamps = sorted({s.stamp_s for s in sim.pop_mocap()})
        if sim.time_s < latency_s + period:
            continue  # the first frame is still on its way
        assert stamps, f"no frame delivered at t = {sim.time_s:.3f} s"
        ages.append(round((sim.time_s - stamps[-1]) / period, 6))
        assert sim.time_s - stamps[-1] >= latency_s - 1e-9  # never before its latency
    assert len(ages) >= 17 and set(ages) == {age_periods}, ages


def test_realism_activity_counts_the_seconds_each_geometric_effect_pushed_each_drone():
    """realism_activity(): zero where the geometry keeps an effect away (hovering high with the
    drones side by side), and the pushed drones' simulated time where it reaches them (here
    made to by a wider wash cylinder and a larger rotor, not by moving the robot)."""
    from fpr_sim.realism import RealismProfile

    desc = load_description("3dsr")
    prof = RealismProfile(name="geo", prop_wash=True, prop_wash_fraction=0.3, ground_effect=True)
    sim = Simulator(desc, profile=prof)
    q0 = sim.fpr.nominal_configuration()
    q0[7] += 0.3  # one leg tilted: its drone is no longer level with the others
    cmds = _hover(sim, q0)
    _fly(sim, cmds, 0.2)
    assert sim.realism_activity() == {"prop_wash": [0.0] * 3, "ground_effect": [0.0] * 3}
    heights = [s.position_m[2] for s in sim.drone_states()]
    sim._footprint[:] = 50.0  # every drone inside every other's wash cylinder
    sim._rotor_r[:] = 50.0  # and in ground effect
    _fly(sim, cmds, 0.2)
    act = sim.realism_activity()
    assert act["ground_effect"] == pytest.approx([0.2] * 3, abs=0.01)
    low = int(np.argmin(heights))
    assert heights[low] < min(h for i, h in enumerate(heights) if i != low) - 0.1
    assert act["prop_wash"][low] == pytest.approx(0.2, abs=0.01), (heights, act)
    assert Simulator(desc).realism_activity() == {}  # effects off: nothing to report
