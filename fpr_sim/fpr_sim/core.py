"""Headless simulator of a flying parallel robot (no rclpy): MuJoCo physics of the whole robot
generated from the robot description, one emulated PX4 per drone, realism effects, MOCAP samples.

Time is an integer count of physics steps (t = k * timestep), so runs are bit-reproducible.
One control period = several physics steps; the inner loops run every `inner_loop_decimation`
physics steps, MOCAP is sampled at `mocap_rate_hz` (at the first physics step at or after each
sample time). Before each such event, `mj_step1` gives fresh kinematics for that instant; the
steps in between are batched in C (`mj_step(nstep=...)`). After every batch the MuJoCo warning
counters are checked: any new warning raises SimulationError (MuJoCo would otherwise reset the
state silently and keep going).

Coordinates out are fpr_model's: q = [xi_p, h_p (x y z w), joints], v_q with the platform's
angular velocity in the WORLD frame (MuJoCo's free joint gives it in the body frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import yaml

from fpr_mavlink_bridge.thrust_curve import ThrustCurve, load_thrust_curve
from fpr_model import quaternion as quat
from fpr_model.description import RobotDescription, resolve_config_path
from fpr_model.model import FprModel
from fpr_sim import realism as rl
from fpr_sim.autopilot import (
    ConfigError,
    InnerLoop,
    InnerLoopGains,
    OffboardConfig,
    Px4StateMachine,
    Setpoint,
)
from fpr_sim.autopilots import AutopilotBackend
from fpr_sim.autopilots.emulated import EmulatedBackend
from fpr_sim.mjcf import build_model, set_configuration


class SimulationError(RuntimeError):
    """MuJoCo raised a warning (instability, bad qacc, ...) or the state became non-finite."""


_WARNING_NAMES = {int(v): k for k, v in mujoco.mjtWarning.__members__.items() if k != "mjNWARNING"}


@dataclass(frozen=True)
class SimConfig:
    """Simulator timing and the emulated autopilots (config/params/sim.yaml)."""

    physics_rate_hz: float = 1000.0
    control_period_s: float = 0.005
    inner_loop_rate_hz: float = 250.0
    mocap_rate_hz: float = 200.0
    gains: InnerLoopGains = field(default_factory=InnerLoopGains)
    offboard: OffboardConfig = field(default_factory=OffboardConfig)
    thrust_curve: ThrustCurve = field(
        default_factory=lambda: ThrustCurve(
            hover_thrust_n=10.297, hover_thrust_normalized=0.5961, mdl_fac=0.1
        )
    )
    battery_voltage_v: float = 12.6

    def __post_init__(self) -> None:
        if not (100.0 <= self.physics_rate_hz <= 20000.0):
            raise ConfigError(f"physics_rate_hz = {self.physics_rate_hz}: must be in [100, 20000]")
        dt = 1.0 / self.physics_rate_hz
        n = self.control_period_s / dt
        if not (self.control_period_s > 0 and abs(n - round(n)) < 1e-6 and round(n) >= 1):
            raise ConfigError(
                f"control_period_s = {self.control_period_s}: must be a positive multiple of the "
                f"physics step {dt} s"
            )
        k = self.physics_rate_hz / self.inner_loop_rate_hz
        if not (abs(k - round(k)) < 1e-6 and round(k) >= 1):
            raise ConfigError(
                f"inner_loop_rate_hz = {self.inner_loop_rate_hz}: must divide physics_rate_hz"
            )
        if not (1.0 <= self.mocap_rate_hz <= self.physics_rate_hz):
            raise ConfigError(f"mocap_rate_hz = {self.mocap_rate_hz}: must be in [1, physics]")

    @property
    def timestep_s(self) -> float:
        return 1.0 / self.physics_rate_hz

    @property
    def steps_per_period(self) -> int:
        return round(self.control_period_s * self.physics_rate_hz)

    @property
    def inner_loop_decimation(self) -> int:
        return round(self.physics_rate_hz / self.inner_loop_rate_hz)

    @property
    def inner_loop_period_s(self) -> float:
        """Time between two inner-loop ticks [s]: a whole number of physics steps."""
        return self.inner_loop_decimation * self.timestep_s


def sim_parameters(path: str | Path = "sim.yaml") -> dict[str, Any]:
    """The `ros__parameters` of the fpr_sim node in a parameter file (a path or a name under
    config/params)."""
    p = resolve_config_path(path, "params")
    data = yaml.safe_load(p.read_text()) or {}
    try:
        return dict(data["fpr_sim"]["ros__parameters"])
    except (KeyError, TypeError):
        raise ConfigError(f"{p}: expected fpr_sim: ros__parameters: ...") from None


def sim_config_from_parameters(params: dict[str, Any]) -> SimConfig:
    """SimConfig from the flat/nested parameter dict of sim.yaml (or the node's parameters)."""
    ap = dict(params.get("autopilot", {}) or {})
    ob_keys = {f for f in OffboardConfig.__dataclass_fields__}
    ob = {k: ap.pop(k) for k in list(ap) if k in ob_keys}
    curve_file = params.get("thrust_curve_file", "thrust_curve.yaml")
    curve = load_thrust_curve(resolve_config_path(curve_file, "params"))
    try:
        return SimConfig(
            physics_rate_hz=float(params.get("physics_rate_hz", 1000.0)),
            control_period_s=float(params.get("control_period_s", 0.005)),
            inner_loop_rate_hz=float(params.get("inner_loop_rate_hz", 250.0)),
            mocap_rate_hz=float(params.get("mocap_rate_hz", 200.0)),
            gains=InnerLoopGains.from_mapping(ap),
            offboard=OffboardConfig(**ob),
            thrust_curve=curve,
            battery_voltage_v=float(params.get("battery_voltage_v", 12.6)),
        )
    except TypeError as exc:
        raise ConfigError(f"sim config: {exc}") from None


def load_sim_config(path: str | Path = "sim.yaml") -> SimConfig:
    return sim_config_from_parameters(sim_parameters(path))


@dataclass
class DroneTruth:
    """Ground truth of one drone: CoM position [m] and velocity [m/s] (world), attitude (x y z w,
    body FLU in world ENU), body rates (FLU) [rad/s], actual thrust [N] and body moments [N m]
    about the CoM (FLU), and the autopilot's state."""

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    quat_xyzw: np.ndarray
    omega_body_rad_s: np.ndarray
    thrust_n: float
    moment_body_n_m: np.ndarray
    armed: bool
    mode: str


class Simulator:
    """The whole robot, its emulated autopilots and the realism effects.

    Typical use: ``sim = Simulator(load_description("3dsr")); sim.reset();
    sim.set_command(i, thrust_n, q_xyzw) for each drone; sim.step_control_period()``.
    """

    #: contacts are computed when a geom may come this close to the ground within a period [m]
    CONTACT_MARGIN_M = 0.05

    def __init__(
        self,
        description: RobotDescription,
        config: SimConfig | None = None,
        profile: rl.RealismProfile | None = None,
        seed: int = 0,
        faults: rl.FaultSchedule | None = None,
    ) -> None:
        self.desc = description
        self.faults = faults or rl.FaultSchedule()
        self.backend: AutopilotBackend = EmulatedBackend()
        self.cfg = config or SimConfig()
        self.profile = profile or rl.RealismProfile(name="ideal")
        self.seed = int(seed)
        self.n = description.n_drones
        self.fpr = FprModel(description)
        self._rngs = rl.rngs(self.seed, self.profile)
        self.mjcf_options = rl.mjcf_options(
            description, self.profile, self._rngs["mass"], self.cfg.timestep_s
        )
        self.model, self.layout, self.mjcf = build_model(description, self.mjcf_options)
        self.data = mujoco.MjData(self.model)
        ground = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "ground")
        geoms = [g for g in range(self.model.ngeom) if g != ground]
        self._robot_geoms = (
            slice(geoms[0], geoms[-1] + 1)
            if geoms == list(range(geoms[0], geoms[-1] + 1))
            else np.array(geoms)
        )
        self._rbound = self.model.geom_rbound[self._robot_geoms].copy()
        self._body_names = list(self.layout.mocap_bodies)
        self._body_ids = [self.layout.mocap_bodies[b] for b in self._body_names]
        for i, lim in enumerate(self.faults.thrust_limit_n):
            if lim > 0:
                self.set_thrust_limit(i, lim)
        self.reset()

    def set_thrust_limit(self, index: int, thrust_n: float) -> None:
        """Cap what drone `index`'s four motors really give to `thrust_n` in total [N] (fault
        injection: a weak battery or motor; the autopilot and the controller are not told)."""
        if not (math.isfinite(thrust_n) and thrust_n > 0):
            raise ConfigError(f"thrust limit of drone {index + 1}: {thrust_n} must be > 0")
        name = self.desc.drones[index].name
        for r in range(4):
            a = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{name}_rotor{r}")
            if a < 0:
                raise ConfigError(f"no actuator {name}_rotor{r} in the MuJoCo model")
            self.model.actuator_ctrlrange[a, 1] = thrust_n / 4.0

    # ------------------------------------------------------------------------------- state
    def reset(
        self,
        q0: np.ndarray | None = None,
        drone_attitudes_xyzw: list[np.ndarray] | None = None,
        *,
        on_stand: bool = True,
    ) -> None:
        """Start at configuration q0 (default: the description's nominal), at rest, the drones at
        the given attitudes (default level), motors off, autopilots disarmed in their initial
        mode. With `on_stand`, the robot is held still until every drone is armed in OFFBOARD
        (or :meth:`release_stand`)."""
        m, d, lay = self.model, self.data, self.layout
        mujoco.mj_resetData(m, d)
        q = self.fpr.nominal_configuration() if q0 is None else np.asarray(q0, dtype=float)
        self.fpr.validate_state(q)
        set_configuration(m, d, lay, q)
        for a in lay.drone_ball_qpos_adr:
            d.qpos[a : a + 4] = (1.0, 0.0, 0.0, 0.0)
        mujoco.mj_kinematics(m, d)
        for i, (b, a) in enumerate(zip(lay.drone_bodies, lay.drone_ball_qpos_adr, strict=True)):
            want = (
                quat.IDENTITY_XYZW
                if drone_attitudes_xyzw is None
                else quat.normalized(np.asarray(drone_attitudes_xyzw[i], dtype=float))
            )
            x = quat.wxyz_to_xyzw(d.xquat[b])
            ball = quat.hamilton(quat.conjugate(x), want)
            d.qpos[a : a + 4] = quat.xyzw_to_wxyz(ball)
        mujoco.mj_forward(m, d)
        self.step_count = 0
        self.on_stand = on_stand
        self.release_time_s: float | None = None if on_stand else 0.0
        self.autopilots = [
            InnerLoop(self.cfg.gains, self.cfg.thrust_curve, dr.arm_length_m)
            for dr in self.desc.drones
        ]
        self.px4 = [Px4StateMachine(self.cfg.offboard) for _ in range(self.n)]
        self._land_z: dict[int, float] = {}  # drone -> CoM height at the last inner tick, landing
        # simulated seconds in which each geometry-dependent effect pushed each drone (whether
        # a profile's wash or ground effect ever acted in a flight: realism_activity())
        self._active_s = {"prop_wash": [0.0] * self.n, "ground_effect": [0.0] * self.n}
        self.active: list[Setpoint | None] = [None] * self.n
        self._rngs = rl.rngs(self.seed, self.profile)
        p = self.profile
        self.gusts = rl.GustProcess(
            self.n, p.gust_std_n, p.gust_correlation_time_s, self._rngs["gusts"]
        )
        self.mocap = rl.MocapChannel(
            p.mocap_position_noise_m,
            math.radians(p.mocap_rotation_noise_deg),
            p.mocap_latency_s,
            p.mocap_drop_fraction,
            self._rngs["mocap"],
        )
        self._mocap_k = 0
        self._forward_step = -1
        self._warnings = self._warning_total()
        self._rotor_r = np.array([dr.rotor_diameter_m / 2 for dr in self.desc.drones])
        self._footprint = np.array(
            [dr.arm_length_m + dr.rotor_diameter_m / 2 for dr in self.desc.drones]
        )
        self._sample_mocap()
        self.backend.reset(self)

    def attach_autopilot(self, backend: AutopilotBackend) -> None:
        """Fly the drones on `backend` instead of the emulated PX4 (fpr_sim.autopilots)."""
        self.backend = backend
        backend.reset(self)

    @property
    def time_s(self) -> float:
        return self.step_count * self.cfg.timestep_s

    def release_stand(self) -> None:
        if self.on_stand:
            self.release_time_s = self.time_s
        self.on_stand = False

    @property
    def flight_time_s(self) -> float | None:
        """Simulated time since the stand let go (None while on it): the time base of the
        FaultSchedule."""
        return None if self.release_time_s is None else self.time_s - self.release_time_s

    # ---------------------------------------------------------------------------- commands
    def set_setpoint(self, index: int, sp: Setpoint) -> bool:
        """A PX4 set-point (normalized thrust, ENU/FLU attitude) as MAVLink delivers it."""
        return self.px4[index].on_setpoint(self.time_s, sp)

    def set_command(self, index: int, thrust_n: float, attitude_xyzw) -> bool:
        """Direct mode (ROS topic DroneCommand): thrust [N] along body +z and attitude (x y z w,
        body FLU in world ENU). The thrust becomes PX4 normalized thrust through the shared
        thrust curve; the drone is armed in OFFBOARD by its first command. False (and nothing
        applied) for a non-finite or non-unit command."""
        if not (math.isfinite(thrust_n) and thrust_n >= 0.0):
            self.px4[index].rejected_setpoints += 1
            return False
        u, _ = self.cfg.thrust_curve.normalized_from_newtons(float(thrust_n))
        q = tuple(map(float, attitude_xyzw))
        ok = self.px4[index].on_setpoint(self.time_s, Setpoint(u, q))
        if ok:
            self.px4[index].force_offboard(self.time_s)
        return ok

    # -------------------------------------------------------------------------------- step
    def _warning_total(self) -> int:
        return int(self.data.warning.number.sum())

    def _check(self) -> None:
        total = self._warning_total()
        if total != self._warnings:
            counts = self.data.warning.number
            which = [_WARNING_NAMES.get(i, str(i)) for i, c in enumerate(counts) if c > 0]
            self._warnings = total
            raise SimulationError(
                f"MuJoCo warning at t = {self.time_s:.4f} s: {', '.join(which)} (the state "
                "diverged; MuJoCo would reset it silently)"
            )

    def _inner_tick(self) -> None:
        d, lay = self.data, self.layout
        dt = self.cfg.inner_loop_period_s
        p = self.profile
        extra = p.gust_std_n > 0 or p.prop_wash or p.ground_effect
        self.backend.inner_tick(self)
        xm = d.xmat.tolist() if extra else None
        if extra:
            forces = self.gusts.step(dt).copy()
            bodies = lay.drone_bodies
            zaxes = [(xm[b][2], xm[b][5], xm[b][8]) for b in bodies]
            af = d.actuator_force.tolist()  # of the previous step (actuation runs in mj_step2)
            thrusts = [af[a0] + af[a1] + af[a2] + af[a3] for a0, a1, a2, a3 in lay.motor_actuators]
            xi = d.xipos.tolist()
            pos = [xi[b] for b in bodies]
            if p.prop_wash:
                wash = rl.prop_wash_forces(
                    pos, zaxes, thrusts, self._footprint, p.prop_wash_fraction, p.prop_wash_decay_m
                )
                forces += wash
                acted = self._active_s["prop_wash"]
                for i, pushed in enumerate(wash.any(axis=1).tolist()):
                    if pushed:
                        acted[i] += dt
            if p.ground_effect:
                acted = self._active_s["ground_effect"]
                for i in range(self.n):
                    k = rl.ground_effect_factor(
                        pos[i][2], float(self._rotor_r[i]), p.ground_effect_max_factor
                    )
                    if k != 1.0:
                        forces[i] += (k - 1.0) * thrusts[i] * np.array(zaxes[i])
                        acted[i] += dt
            d.xfrc_applied[bodies, 0:3] = forces

    def realism_activity(self) -> dict[str, list[float]]:
        """Per enabled geometry-dependent effect of the profile (`prop_wash`, `ground_effect`):
        the simulated seconds [s] since reset() in which it pushed each drone. A profile's wash
        is only there if another drone's rotor disc comes above the drone (0 s for every drone
        in Table 2 with the 3dsr), and the ground effect only below one rotor diameter."""
        p = self.profile
        on = {"prop_wash": p.prop_wash, "ground_effect": p.ground_effect}
        return {k: list(v) for k, v in self._active_s.items() if on[k]}

    def _expose_next_mocap(self) -> None:
        """The MOCAP exposure due at this step (_next_mocap_step), on the current d.xpos."""
        self._mocap_k += 1
        self._sample_mocap()

    def _sample_mocap(self) -> None:
        d = self.data
        qw = d.xquat[self._body_ids]
        self.mocap.push_frame(
            self.time_s,
            self._body_names,
            d.xpos[self._body_ids],
            qw[:, [1, 2, 3, 0]],
            drop_all=self.faults.mocap_dropped(self.flight_time_s),
        )

    def _gate_contacts(self) -> None:
        """Collision detection costs a third of a physics step: skip it for a control period in
        which no geom can reach the ground (every geom's bounding sphere well above z = 0)."""
        if not self.mjcf_options.ground:
            return
        d = self.data
        low = float((d.geom_xpos[self._robot_geoms, 2] - self._rbound).min())
        speed = float(np.abs(d.qvel[0:3]).max()) + 10.0  # generous bound on any point's speed
        far = low > self.CONTACT_MARGIN_M + speed * self.cfg.control_period_s
        flag = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        m = self.model
        if far:
            m.opt.disableflags |= flag
        else:
            m.opt.disableflags &= ~flag

    def _next_mocap_step(self) -> int:
        k = self._mocap_k + 1
        return math.ceil(k / self.cfg.mocap_rate_hz * self.cfg.physics_rate_hz - 1e-6)

    def step_control_period(self) -> None:
        """Advance one control period (physics, inner loops, MOCAP sampling)."""
        m, d = self.model, self.data
        end = self.step_count + self.cfg.steps_per_period
        dec = self.cfg.inner_loop_decimation
        if self.on_stand:
            if all(self.backend.flying(i) for i in range(self.n)):
                self.release_stand()
        if self.on_stand:
            # held on the stand: time, autopilot state machines, MOCAP and the wind go on,
            # physics waits. The gusts advance at every inner tick as in flight, so that their
            # force at a given simulated time is the same whenever the stand lets go (a flight
            # that starts its trajectory at a fixed time meets the same gusts on every run)
            dt_inner = self.cfg.inner_loop_period_s
            while self.step_count < end:
                nxt = min(end, self._next_mocap_step())
                if self.step_count % dec == 0:
                    self.backend.stand_tick(self)
                    self.gusts.step(dt_inner)
                self.step_count = min(nxt, (self.step_count // dec + 1) * dec)
                if self.step_count == self._next_mocap_step():
                    self._expose_next_mocap()
            return
        self._gate_contacts()
        while self.step_count < end:
            s = self.step_count
            inner_due = s % dec == 0
            mocap_step = self._next_mocap_step()
            mocap_due = s == mocap_step
            mujoco.mj_step1(m, d)
            if mocap_due:
                self._expose_next_mocap()
            if inner_due:
                self._inner_tick()
            mujoco.mj_step2(m, d)
            s += 1
            nxt = min(end, (s // dec + 1) * dec if s % dec else s, self._next_mocap_step())
            if nxt > s:
                mujoco.mj_step(m, d, nxt - s)
                s = nxt
            self.step_count = s
            self._check()
        if not np.all(np.isfinite(d.qpos)):
            raise SimulationError(f"non-finite state at t = {self.time_s:.4f} s")
        if self.step_count == self._next_mocap_step():
            # an exposure on the period's boundary is taken now, on the integrated state (d.xpos
            # of mj_step is the previous step's): taken at the next period's first mj_step1, it
            # missed pop_mocap() at this boundary and every frame came one period late, with or
            # without MOCAP latency
            mujoco.mj_kinematics(m, d)
            self._expose_next_mocap()

    def run(self, duration_s: float) -> None:
        for _ in range(round(duration_s / self.cfg.control_period_s)):
            self.step_control_period()

    # ------------------------------------------------------------------------ ground truth
    def configuration(self) -> np.ndarray:
        """q of fpr_model: [xi_p, h_p (x y z w), joints]."""
        d = self.data
        q = np.empty(self.fpr.nq_config)
        q[0:3] = d.qpos[0:3]
        q[3:7] = quat.wxyz_to_xyzw(d.qpos[3:7])
        q[7:] = d.qpos[self.layout.joint_qpos_adr]
        return q

    def velocity(self) -> np.ndarray:
        """v_q of fpr_model: platform linear (world), angular (WORLD frame), joint rates."""
        d = self.data
        v = np.empty(self.fpr.n_q)
        v[0:3] = d.qvel[0:3]
        v[3:6] = quat.to_matrix(quat.wxyz_to_xyzw(d.qpos[3:7])) @ d.qvel[3:6]
        v[6:] = d.qvel[self.layout.joint_dof_adr]
        return v

    def drone_states(self) -> list[DroneTruth]:
        """Ground truth of every drone at the current time."""
        return [self.drone_state(i) for i in range(self.n)]

    def drone_state(self, i: int) -> DroneTruth:
        """Ground truth of drone i at the current time (see :class:`DroneTruth`)."""
        m, d, lay = self.model, self.data, self.layout
        if self._forward_step != self.step_count:
            mujoco.mj_forward(m, d)  # fresh kinematics/actuator forces for this instant
            self._forward_step = self.step_count
        res = np.zeros(6)
        b = lay.drone_bodies[i]
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, b, res, 1)
        r = d.xmat[b].reshape(3, 3)
        com_local = r.T @ (d.xipos[b] - d.xpos[b])
        # objectVelocity (local) is at the body frame origin O_i: move it to the CoM
        v_com = r @ (res[3:6] + np.cross(res[0:3], com_local))
        forces = d.actuator_force[lay.motor_actuators[i]]
        moment = np.zeros(3)
        for a, s_, f in zip(lay.motor_actuators[i], lay.motor_sites[i], forces, strict=True):
            arm = m.site_pos[s_] - com_local
            moment += np.cross(arm, [0.0, 0.0, f])
            moment[2] += m.actuator_gear[a][5] * f
        return DroneTruth(
            position_m=d.xipos[b].copy(),
            velocity_m_s=v_com,
            quat_xyzw=quat.wxyz_to_xyzw(d.xquat[b]),
            omega_body_rad_s=res[0:3].copy(),
            thrust_n=float(forces.sum()),
            moment_body_n_m=moment,
            armed=self.backend.armed(i),
            mode=self.backend.mode_name(i),
        )

    def pop_mocap(self, dropped_as_nan: bool = False) -> list[rl.MocapSample]:
        """MOCAP samples delivered by now (after noise, drop-outs and latency), oldest first;
        dropped bodies left out, or as NaN poses with `dropped_as_nan`."""
        return self.mocap.pop_due(self.time_s, dropped_as_nan)

    @property
    def mocap_body_names(self) -> list[str]:
        return list(self._body_names)


def shortest_arc_attitude(force_world: np.ndarray) -> np.ndarray:
    """Attitude (x y z w) whose body +z points along `force_world`, reached from level by the
    smallest rotation (no yaw about the force). For hover commands in tests and benchmarks."""
    f = np.asarray(force_world, dtype=float)
    nrm = float(np.linalg.norm(f))
    if not nrm > 0:
        raise ValueError("force_world must be non-zero")
    u = f / nrm
    axis = np.cross([0.0, 0.0, 1.0], u)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        if u[2] > 0:
            return quat.IDENTITY_XYZW.copy()
        return np.array([1.0, 0.0, 0.0, 0.0])
    return quat.exp_map(axis / s * math.atan2(s, float(u[2])))


def hover_commands(fpr: FprModel, q: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """(thrust [N], attitude x y z w) per drone holding the robot still at q: fpr_model's static
    hover forces (eq. 29 with dv_q = 0, v_q = 0), thrust along each force."""
    f = fpr.hover_forces(q).reshape(-1, 3)
    return [(float(np.linalg.norm(fi)), shortest_arc_attitude(fi)) for fi in f]


def along_leg_attitudes(fpr: FprModel, q: np.ndarray) -> list[np.ndarray]:
    """Level attitudes (x y z w) at configuration q, drone i's x axis along the horizontal
    direction of its leg's mount R(h_p) A_i (world): the heading the controller commands by
    default (fpr_controller.blocks.mount_heading_vectors, offset 0), so that a drone does not
    have to turn when the stand lets go. With radial legs (3dsr, 4dsr) it is the direction from
    the platform centre to the drone; a mount at the centre falls back to that direction."""
    q = np.asarray(q, dtype=float)
    r = quat.to_matrix(q[3:7])
    out = []
    for leg, xi in zip(fpr.description.legs, fpr.tip_positions(q), strict=True):
        d = r @ np.asarray(leg.mount_position_m, dtype=float)
        if math.hypot(d[0], d[1]) < 1e-6:
            d = xi - q[0:3]
        yaw = math.atan2(d[1], d[0])
        out.append(np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]))
    return out
