"""A closed-loop plant for testing and benchmarking the estimator without the simulator: the
robot's own forward dynamics (eq. 23, FprModel) integrated in small steps, driven by a
computed-torque law on the true state (eq. 27-29), with a MOCAP emulator (noise, rate, latency,
drops, outliers). The plant may use a different model than the filter (mass mismatch).
Pure core: no rclpy."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fpr_estimator.bodies import BodyPose
from fpr_model import quaternion as quat
from fpr_model.description import RobotDescription, parse_description
from fpr_model.model import FprModel


def noisy_body_poses(
    poses: dict[str, BodyPose],
    rng: np.random.Generator,
    sigma_position_m: float = 1e-3,
    sigma_rotation_rad: float = math.radians(0.5),
) -> dict[str, BodyPose]:
    """MOCAP poses with fpr_sim's noise model (config/params/realism.yaml, `paper`): white
    position noise [m] and a rotation vector [rad] per axis applied on the world side."""
    out = {}
    for name, p in poses.items():
        rv = rng.normal(0.0, sigma_rotation_rad, 3)
        out[name] = BodyPose(
            p.position_m + rng.normal(0.0, sigma_position_m, 3),
            quat.hamilton(quat.exp_map(rv), p.quat_xyzw),
        )
    return out


def perturbed_description(desc: RobotDescription, mass_scale: float) -> RobotDescription:
    """The same robot with every mass (platform, legs, drones) scaled by `mass_scale`, built
    through parse_description on a modified copy of the parsed YAML (RobotDescription.raw)."""
    raw = copy.deepcopy(desc.raw)

    def scale(d: object) -> None:
        if isinstance(d, dict):
            for k, v in d.items():
                if k == "mass_kg" and isinstance(v, int | float):
                    d[k] = float(v) * mass_scale
                else:
                    scale(v)
        elif isinstance(d, list):
            for x in d:
                scale(x)

    scale(raw)
    return parse_description(raw, source=f"{desc.source} (masses x{mass_scale})")


def sinusoid_reference(model: FprModel, scale: float = 1.0) -> Callable[[float], np.ndarray]:
    """A smooth reference q(t) around the nominal configuration moving every degree of freedom
    (platform translation 0.1-0.3 m, roll/pitch/yaw 0.1-0.3 rad, legs 0.15 rad)."""
    q0 = model.nominal_configuration()
    n = model.n_q
    amp = np.zeros(n)
    amp[0:6] = [0.3, 0.2, 0.15, 0.1, 0.1, 0.3]
    amp[6:] = 0.15
    amp *= scale
    per = np.array([4.0, 3.0, 5.0, 3.5, 4.5, 6.0] + [4.0 + 0.5 * k for k in range(n - 6)])
    ph = np.linspace(0.0, 2.0, n)

    def ref(t: float) -> np.ndarray:
        # ramp the amplitude in over the first second so that the start is at rest
        r = min(1.0, t) ** 3 * (10 - 15 * min(1.0, t) + 6 * min(1.0, t) ** 2)
        return model.integrate(q0, r * amp * np.sin(2 * math.pi * t / per + ph), 1.0)

    return ref


@dataclass
class MocapProfile:
    """MOCAP emulation: rate [Hz], noise (1 sigma) on position [m], rotation [rad] and joints
    [rad], delivery latency [s], drop probability, outlier probability and size [m]."""

    rate_hz: float = 200.0
    sigma_position_m: float = 1e-3
    sigma_rotation_rad: float = math.radians(0.5)
    sigma_joint_rad: float = math.radians(0.5) * math.sqrt(2.0)
    latency_s: float = 0.0
    drop_probability: float = 0.0
    outlier_probability: float = 0.0
    outlier_m: float = 0.1
    dropout: tuple[float, float] | None = None  # [start, end) with no measurement at all


IDEAL = MocapProfile()
PAPER_LIKE = MocapProfile(latency_s=0.005, drop_probability=0.01)


@dataclass
class Measurement:
    stamp_s: float
    arrival_s: float
    q: np.ndarray
    outlier: bool


class ModelPlant:
    """Plant = `plant_model` forward dynamics; controller = computed torque with
    `control_model` (what the filter believes); forces held between control ticks."""

    def __init__(
        self,
        plant_model: FprModel,
        control_model: FprModel,
        reference: Callable[[float], np.ndarray],
        *,
        kp: float = 7.0,
        kd: float = 5.0,
        sim_dt_s: float = 0.001,
        seed: int = 0,
    ):
        self.pm = plant_model
        self.cm = control_model
        self.ref = reference
        self.kp, self.kd = kp, kd
        self.sim_dt = sim_dt_s
        self.rng = np.random.default_rng(seed)
        self.t = 0.0
        self.q = reference(0.0)
        self.v = np.zeros(plant_model.n_q)
        self.f = control_model.hover_forces(self.q)
        self.a = np.zeros(plant_model.n_q)

    def _ref_derivs(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        h = 1e-3
        m = self.cm
        qm, q0, qp = self.ref(t - h), self.ref(t), self.ref(t + h)
        vm = m.difference(qm, q0) / h
        vp = m.difference(q0, qp) / h
        return q0, 0.5 * (vm + vp), (vp - vm) / h

    def control(self) -> np.ndarray:
        """Computed-torque forces (eq. 27-29) on the true state, with the control model."""
        qr, vr, ar = self._ref_derivs(self.t)
        e = self.cm.difference(self.q, qr)
        dv = ar + self.kd * (vr - self.v) + self.kp * e
        ev = self.cm.evaluate(self.q, self.v)
        self.f = self.cm.inverse_dynamics(ev, dv)
        return self.f

    def advance(self, duration_s: float) -> None:
        """Integrate the plant over duration_s with the held forces (semi-implicit Euler)."""
        steps = max(1, round(duration_s / self.sim_dt))
        dt = duration_s / steps
        for _ in range(steps):
            self.a = self.pm.forward_dynamics(self.pm.evaluate(self.q, self.v), self.f)
            self.v = self.v + dt * self.a
            self.q = self.pm.integrate(self.q, self.v, dt)
            self.t += dt

    def measure(self, profile: MocapProfile, stamp_s: float) -> Measurement | None:
        """A noisy MOCAP configuration of the current true state (None when dropped)."""
        if profile.dropout and profile.dropout[0] <= stamp_s < profile.dropout[1]:
            return None
        if self.rng.random() < profile.drop_probability:
            return None
        n = self.pm.n_q
        noise = np.concatenate(
            [
                self.rng.normal(0, profile.sigma_position_m, 3),
                self.rng.normal(0, profile.sigma_rotation_rad, 3),
                self.rng.normal(0, profile.sigma_joint_rad, n - 6),
            ]
        )
        outlier = bool(self.rng.random() < profile.outlier_probability)
        if outlier:
            d = self.rng.normal(0, 1, 3)
            noise[0:3] += profile.outlier_m * d / np.linalg.norm(d)
        q = self.pm.integrate(self.q, noise, 1.0)
        return Measurement(stamp_s, stamp_s + profile.latency_s, q, outlier)


@dataclass
class Trace:
    """Per control tick: time [s], estimate error (tangent space, n_q) and velocity error (n_q)
    against the truth at the same time, stale flag, covariance trace of the position block."""

    t: np.ndarray
    q_err: np.ndarray
    v_err: np.ndarray
    stale: np.ndarray
    pos_var: np.ndarray
    step_us: np.ndarray  # wall time of each measurement's predict + update [us]
    #: the same steps' CPU time of the calling thread [us] (without the waits for a CPU)
    step_cpu_us: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def rms(self, t0: float = 1.0, t1: float = math.inf) -> dict[str, float]:
        """RMS errors over t in [t0, t1): position [m] (norm), rotation [rad] (norm), joints
        [rad] (per coordinate), linear [m/s], angular [rad/s] and joint [rad/s] velocity."""
        k = (self.t >= t0) & (self.t < t1)
        e, v = self.q_err[k], self.v_err[k]

        def nrm(x: np.ndarray) -> float:
            return float(np.sqrt(np.mean(np.sum(x * x, axis=1))))

        return {
            "position_m": nrm(e[:, 0:3]),
            "rotation_rad": nrm(e[:, 3:6]),
            "joint_rad": float(np.sqrt(np.mean(e[:, 6:] ** 2))),
            "linear_velocity_m_s": nrm(v[:, 0:3]),
            "angular_velocity_rad_s": nrm(v[:, 3:6]),
            "joint_velocity_rad_s": float(np.sqrt(np.mean(v[:, 6:] ** 2))),
        }


def fly(
    plant: ModelPlant,
    filters: dict,
    profile: MocapProfile,
    duration_s: float,
    *,
    control_hz: float = 200.0,
    on_measurement: Callable[[str, Measurement, object], None] | None = None,
) -> dict[str, Trace]:
    """Fly the plant closed-loop for duration_s; every filter gets the same commanded forces and
    the same MOCAP samples (delivered at their arrival time, stamped with their exposure time)
    and is read at every control tick. Returns one Trace per filter name."""
    import time

    dt = 1.0 / control_hz
    n_ticks = round(duration_s / dt)
    next_meas = 0.0
    pending: list[Measurement] = []
    rec = {k: {"t": [], "e": [], "v": [], "s": [], "p": [], "us": [], "cpu": []} for k in filters}
    for _ in range(n_ticks):
        t = plant.t
        while next_meas <= t + 1e-9:
            # sample the truth at its exposure time (the tick grid contains it at 100/200 Hz);
            # stamped with the tick's own time, not a sum of 1/rate that differs from it by
            # rounding (a stamp 1e-16 s before the filter's state time is an earlier stamp)
            stamp = t if abs(next_meas - t) <= 1e-9 else next_meas
            m = plant.measure(profile, stamp)
            if m is not None:
                pending.append(m)
            next_meas += 1.0 / profile.rate_hz
        arrived = [m for m in pending if m.arrival_s <= t + 1e-9]
        pending = [m for m in pending if m.arrival_s > t + 1e-9]
        f = plant.control()
        for name, kf in filters.items():
            r = rec[name]
            for m in arrived:
                c0 = time.thread_time()
                t0 = time.perf_counter()
                kf.predict_to(t)
                res = kf.update(m.stamp_s, m.q)
                r["us"].append((time.perf_counter() - t0) * 1e6)
                r["cpu"].append((time.thread_time() - c0) * 1e6)
                if on_measurement:
                    on_measurement(name, m, res)
            kf.predict_to(t)
            est = kf.estimate()
            if est.q is not None and kf.initialized:
                r["t"].append(t)
                r["e"].append(plant.pm.difference(plant.q, est.q))
                r["v"].append(est.v - plant.v)
                r["s"].append(est.stale)
                r["p"].append(float(np.trace(est.covariance[0:3, 0:3])))
            kf.set_input(t, f)
        plant.advance(dt)
    return {
        k: Trace(
            np.array(r["t"]),
            np.array(r["e"]),
            np.array(r["v"]),
            np.array(r["s"], dtype=bool),
            np.array(r["p"]),
            np.array(r["us"]),
            np.array(r["cpu"]),
        )
        for k, r in rec.items()
    }
