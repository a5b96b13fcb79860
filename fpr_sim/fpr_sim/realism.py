"""Realism profiles (config/params/realism.yaml): what the real prototype suffered (paper sections
5.2 and 5.5), each effect switchable, every random draw from a seeded numpy Generator so that a run
is reproducible. Pure numpy.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fpr_common.keys import UnknownKeyError, check_keys
from fpr_model.description import RobotDescription, resolve_config_path
from fpr_sim.autopilot import ConfigError
from fpr_sim.mjcf import BodyInertia, MjcfOptions


@dataclass(frozen=True)
class RealismProfile:
    """One profile; every field documented in realism.yaml. Disabled effects are zero/None."""

    name: str
    mocap_position_noise_m: float = 0.0
    mocap_rotation_noise_deg: float = 0.0
    mocap_latency_s: float = 0.0
    mocap_drop_fraction: float = 0.0
    mass_error_fraction: float = 0.0
    mass_error_distribution: str = "sign"  # "sign": exactly +-fraction; "uniform": in [-f, f]
    drone_com_offset_m: tuple[float, float, float] | None = None
    gust_std_n: float = 0.0
    gust_correlation_time_s: float = 1.0
    prop_wash: bool = False
    prop_wash_fraction: float = 0.0
    prop_wash_decay_m: float = 1.0
    ground_effect: bool = False
    ground_effect_max_factor: float = 1.5
    thrust_limit_n: float | None = None
    motor_time_constant_s: float = 0.0
    #: inertial and air-data sensors (autopilot px4_sitl only: the emulated PX4 reads the truth)
    imu_accel_noise_m_s2: float = 0.0
    imu_accel_bias_m_s2: float = 0.0
    imu_gyro_noise_rad_s: float = 0.0
    imu_gyro_bias_rad_s: float = 0.0
    imu_mag_noise_gauss: float = 0.0
    imu_baro_noise_m: float = 0.0
    seed_offset: int = 0

    def __post_init__(self) -> None:
        nonneg = (
            "mocap_position_noise_m",
            "mocap_rotation_noise_deg",
            "mocap_latency_s",
            "mass_error_fraction",
            "gust_std_n",
            "prop_wash_fraction",
            "motor_time_constant_s",
            *(f"imu_{k}" for k in IMU_KEYS),
        )
        for k in nonneg:
            v = getattr(self, k)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"realism {self.name}.{k} = {v!r}: must be a finite number >= 0")
        if not (0.0 <= self.mocap_drop_fraction < 1.0):
            raise ConfigError(f"realism {self.name}.mocap_drop_fraction: must be in [0, 1)")
        if self.mass_error_fraction >= 0.9:
            raise ConfigError(f"realism {self.name}.mass_error_fraction: must be < 0.9")
        if self.mass_error_distribution not in ("sign", "uniform"):
            raise ConfigError(
                f"realism {self.name}.mass_error_distribution: 'sign' or 'uniform', got "
                f"{self.mass_error_distribution!r}"
            )
        if self.gust_correlation_time_s <= 0:
            raise ConfigError(f"realism {self.name}.gust_correlation_time_s: must be > 0")
        if self.prop_wash_decay_m <= 0:
            raise ConfigError(f"realism {self.name}.prop_wash_decay_m: must be > 0")
        if self.ground_effect_max_factor < 1.0:
            raise ConfigError(f"realism {self.name}.ground_effect_max_factor: must be >= 1")
        if self.thrust_limit_n is not None and not self.thrust_limit_n > 0:
            raise ConfigError(f"realism {self.name}.thrust_limit_n: must be > 0 (or null)")


#: each block of a profile and its keys (besides `enabled`); anything else is refused
BLOCK_KEYS: dict[str, tuple[str, ...]] = {
    "mocap": ("position_noise_m", "rotation_noise_deg", "latency_s", "drop_fraction"),
    "mass_perturbation": ("fraction", "distribution"),
    "drone_com_offset": ("offset_m",),
    "gusts": ("std_n", "correlation_time_s"),
    "prop_wash": ("fraction", "decay_m"),
    "ground_effect": ("max_factor",),
    "thrust_limit": ("thrust_n",),
    "motor": ("time_constant_s",),
    "imu": (
        "accel_noise_m_s2",
        "accel_bias_m_s2",
        "gyro_noise_rad_s",
        "gyro_bias_rad_s",
        "mag_noise_gauss",
        "baro_noise_m",
    ),
}
IMU_KEYS = BLOCK_KEYS["imu"]


def _profile_from_mapping(
    name: str, raw: dict[str, Any], source: str = "realism.yaml"
) -> RealismProfile:
    """Flatten the documented YAML blocks (each with `enabled`) into a RealismProfile."""
    if not isinstance(raw, dict):
        raise ConfigError(f"realism profile {name!r}: expected a mapping")
    kw: dict[str, Any] = {"name": name}
    try:
        check_keys(raw, [*BLOCK_KEYS, "seed_offset"], f"profiles.{name}", source)
    except UnknownKeyError as exc:
        raise ConfigError(str(exc)) from None

    def block(key: str) -> dict[str, Any] | None:
        b = raw.get(key)
        if b is None:
            return None
        if not isinstance(b, dict):
            raise ConfigError(f"realism {name}.{key}: expected a mapping")
        try:
            check_keys(b, (*BLOCK_KEYS[key], "enabled"), f"profiles.{name}.{key}", source)
        except UnknownKeyError as exc:
            raise ConfigError(str(exc)) from None
        return b if b.get("enabled", True) else None

    if (b := block("mocap")) is not None:
        kw["mocap_position_noise_m"] = float(b.get("position_noise_m", 0.0))
        kw["mocap_rotation_noise_deg"] = float(b.get("rotation_noise_deg", 0.0))
        kw["mocap_latency_s"] = float(b.get("latency_s", 0.0))
        kw["mocap_drop_fraction"] = float(b.get("drop_fraction", 0.0))
    if (b := block("mass_perturbation")) is not None:
        kw["mass_error_fraction"] = float(b.get("fraction", 0.0))
        kw["mass_error_distribution"] = str(b.get("distribution", "sign"))
    if (b := block("drone_com_offset")) is not None:
        off = b.get("offset_m", [0.0, 0.0, 0.0])
        if not (isinstance(off, list) and len(off) == 3):
            raise ConfigError(f"realism {name}.drone_com_offset.offset_m: expected 3 numbers")
        kw["drone_com_offset_m"] = tuple(float(x) for x in off)
    if (b := block("gusts")) is not None:
        kw["gust_std_n"] = float(b.get("std_n", 0.0))
        kw["gust_correlation_time_s"] = float(b.get("correlation_time_s", 1.0))
    if (b := block("prop_wash")) is not None:
        kw["prop_wash"] = True
        kw["prop_wash_fraction"] = float(b.get("fraction", 0.0))
        kw["prop_wash_decay_m"] = float(b.get("decay_m", 1.0))
    if (b := block("ground_effect")) is not None:
        kw["ground_effect"] = True
        kw["ground_effect_max_factor"] = float(b.get("max_factor", 1.5))
    if (b := block("thrust_limit")) is not None:
        kw["thrust_limit_n"] = float(b["thrust_n"])
    if (b := block("motor")) is not None:
        kw["motor_time_constant_s"] = float(b.get("time_constant_s", 0.0))
    if (b := block("imu")) is not None:
        for k in IMU_KEYS:
            kw[f"imu_{k}"] = float(b.get(k, 0.0))
    kw["seed_offset"] = int(raw.get("seed_offset", 0))
    try:
        return RealismProfile(**kw)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"realism profile {name!r}: {exc}") from None


def load_realism(profile: str, path: str | Path = "realism.yaml") -> RealismProfile:
    """Profile `profile` from a realism YAML (a path, or a name under config/params)."""
    p = resolve_config_path(path, "params")
    data = yaml.safe_load(p.read_text())
    profiles = (data or {}).get("profiles")
    if not isinstance(profiles, dict):
        raise ConfigError(f"{p}: expected a top-level mapping `profiles:`")
    try:
        check_keys(data, ("profiles",), "", p)
    except UnknownKeyError as exc:
        raise ConfigError(str(exc)) from None
    if profile not in profiles:
        raise ConfigError(
            f"realism_profile = {profile!r}: not in {p} (profiles: {sorted(profiles)})"
        )
    return _profile_from_mapping(profile, profiles[profile], str(p))


# --------------------------------------------------------------------------------------------


def rngs(seed: int, profile: RealismProfile) -> dict[str, np.random.Generator]:
    """Independent generators per effect, all derived from one seed (adding an effect or drawing
    more from one never changes the others' streams)."""
    names = ("mass", "mocap", "gusts")
    seqs = np.random.SeedSequence([int(seed), int(profile.seed_offset)]).spawn(len(names))
    return {n: np.random.default_rng(s) for n, s in zip(names, seqs, strict=True)}


def mjcf_options(
    desc: RobotDescription, profile: RealismProfile, rng: np.random.Generator, timestep_s: float
) -> MjcfOptions:
    """MuJoCo model options of a profile: perturbed masses/inertias (per body, one draw each,
    inertia scaled with its mass), the drones' CoM offset, motor lag, thrust limit."""
    o = MjcfOptions(
        timestep_s=timestep_s,
        motor_time_constant_s=profile.motor_time_constant_s,
        thrust_limit_n=profile.thrust_limit_n,
    )
    f = profile.mass_error_fraction
    if f > 0:
        bodies = [
            ("platform", desc.platform.mass_kg, desc.platform.com_m, desc.platform.inertia_kg_m2)
        ]
        for leg in desc.legs:
            for el in leg.chain:
                b = el.body
                bodies.append((b.name, b.mass_kg, b.com_m, b.inertia_kg_m2))
            d = leg.drone
            bodies.append((d.name, d.mass_kg, None, d.inertia_kg_m2))
        for name, mass, com, inertia in bodies:
            if profile.mass_error_distribution == "sign":
                k = 1.0 + f * (1.0 if rng.random() < 0.5 else -1.0)
            else:
                k = 1.0 + f * rng.uniform(-1.0, 1.0)
            com_v = None if com is None else np.asarray(com)
            o.inertia_overrides[name] = BodyInertia(mass * k, com_v, np.asarray(inertia) * k)
    for i, leg in enumerate(desc.legs):
        off = (
            leg.drone.com_offset_m
            if profile.drone_com_offset_m is None
            else np.array(profile.drone_com_offset_m)
        )
        o.drone_com_offsets_m[i] = np.asarray(off, dtype=float)
        ov = o.inertia_overrides.get(leg.drone.name)
        if ov is not None:
            o.inertia_overrides[leg.drone.name] = BodyInertia(
                ov.mass_kg, o.drone_com_offsets_m[i], ov.inertia_kg_m2
            )
    return o


class GustProcess:
    """3-D Ornstein-Uhlenbeck force per drone [N], world frame: stationary std `std_n`,
    correlation time `tau_s`, exact discretisation over any step."""

    def __init__(self, n: int, std_n: float, tau_s: float, rng: np.random.Generator) -> None:
        self.std = std_n
        self.tau = tau_s
        self.rng = rng
        self.force = rng.normal(0.0, std_n, (n, 3)) if std_n > 0 else np.zeros((n, 3))

    def step(self, dt_s: float) -> np.ndarray:
        if self.std > 0:
            a = math.exp(-dt_s / self.tau)
            self.force = a * self.force + self.std * math.sqrt(1 - a * a) * self.rng.normal(
                0.0, 1.0, self.force.shape
            )
        return self.force


def ground_effect_factor(height_m: float, rotor_radius_m: float, max_factor: float) -> float:
    """Cheeseman-Bennett in-ground-effect thrust ratio 1 / (1 - (R / 4z)^2) below one rotor
    diameter of height (1 above it), capped at `max_factor` (the formula diverges at z = R/4)."""
    if height_m >= 2.0 * rotor_radius_m:
        return 1.0
    if height_m <= 0.0:
        return max_factor
    r = rotor_radius_m / (4.0 * height_m)
    if r >= 1.0:
        return max_factor
    return min(max_factor, 1.0 / (1.0 - r * r))


def prop_wash_forces(
    positions_m: np.ndarray,
    thrust_axes: np.ndarray,
    thrusts_n: np.ndarray,
    footprint_radius_m: np.ndarray,
    fraction: float,
    decay_m: float,
) -> np.ndarray:
    """Downwash of each drone on the others (n, 3) world [N]: a drone whose centre lies in the
    cylinder below drone i's rotor disc (along -thrust axis, radius = arm + rotor radius) is pushed
    along -axis_i by fraction * T_i * (1 - rho / radius) * exp(-h / decay) (h: depth below i)."""
    # Python floats: n is small and this runs at the inner-loop rate
    pos = np.asarray(positions_m, dtype=float).tolist()
    axes = np.asarray(thrust_axes, dtype=float).tolist()
    thr = np.asarray(thrusts_n, dtype=float).tolist()
    rads = np.asarray(footprint_radius_m, dtype=float).tolist()
    n = len(pos)
    out = np.zeros((n, 3))
    for i in range(n):
        px, py, pz = pos[i]
        ax, ay, az = axes[i]
        rad = rads[i]
        for j in range(n):
            if i == j:
                continue
            rx, ry, rz = pos[j][0] - px, pos[j][1] - py, pos[j][2] - pz
            h = -(rx * ax + ry * ay + rz * az)
            if h <= 0.0:
                continue
            ox, oy, oz = rx + h * ax, ry + h * ay, rz + h * az
            rho = math.sqrt(ox * ox + oy * oy + oz * oz)
            if rho >= rad:
                continue
            k = fraction * thr[i] * (1.0 - rho / rad) * math.exp(-h / decay_m)
            out[j, 0] -= k * ax
            out[j, 1] -= k * ay
            out[j, 2] -= k * az
    return out


def noisy_attitudes(rotvec_world: np.ndarray, q_xyzw: np.ndarray) -> np.ndarray:
    """exp(rotvec_i) o q_i for each row (m, 3) x (m, 4), normalized: each true attitude turned
    by a small world-frame rotation vector [rad]. Vectorised form of quaternion.exp_map and
    quaternion.hamilton (it runs for every MOCAP body at the MOCAP rate)."""
    rv = np.asarray(rotvec_world, dtype=float)
    q = np.asarray(q_xyzw, dtype=float)
    a = np.sqrt(np.einsum("ij,ij->i", rv, rv))
    half = 0.5 * a
    # sin(|r|/2) / |r|, its limit 1/2 at r = 0
    s = np.divide(np.sin(half), a, out=np.full_like(a, 0.5), where=a > 1e-12)
    x1, y1, z1 = rv.T * s
    w1 = np.cos(half)
    x2, y2, z2, w2 = q.T
    out = np.empty((len(a), 4))
    out[:, 0] = w1 * x2 + w2 * x1 + y1 * z2 - z1 * y2
    out[:, 1] = w1 * y2 + w2 * y1 + z1 * x2 - x1 * z2
    out[:, 2] = w1 * z2 + w2 * z1 + x1 * y2 - y1 * x2
    out[:, 3] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    return out / np.sqrt(np.einsum("ij,ij->i", out, out))[:, None]


@dataclass
class MocapSample:
    """One rigid-body pose as a motion-capture driver publishes it (world ENU)."""

    stamp_s: float  # exposure time
    body: str
    position_m: np.ndarray
    quat_xyzw: np.ndarray


@dataclass
class MocapChannel:
    """White noise, latency and drop-outs between the true poses and the published samples.
    A frame (every rigid body at one instant) is processed at once, vectorised."""

    position_noise_m: float
    rotation_noise_rad: float
    latency_s: float
    drop_fraction: float
    rng: np.random.Generator
    queue: deque = field(default_factory=deque)

    def push_frame(
        self,
        stamp_s: float,
        bodies: list[str],
        pos: np.ndarray,
        q_xyzw: np.ndarray,
        drop_all: bool = False,
    ) -> None:
        """pos (m, 3) [m] and q_xyzw (m, 4) of `bodies` at exposure time stamp_s; `drop_all`: a
        scripted dropout (FaultSchedule), every body missing (the random draws still happen,
        so the noise streams after the dropout are those of a run without it)."""
        n = len(bodies)
        keep = self.rng.random(n) >= self.drop_fraction if self.drop_fraction > 0 else None
        if drop_all:
            keep = np.zeros(n, dtype=bool)
        if self.position_noise_m > 0:
            pos = pos + self.rng.normal(0.0, self.position_noise_m, (n, 3))
        if self.rotation_noise_rad > 0:
            rv = self.rng.normal(0.0, self.rotation_noise_rad, (n, 3))
            q_xyzw = noisy_attitudes(rv, q_xyzw)
        self.queue.append((stamp_s + self.latency_s, stamp_s, bodies, pos, q_xyzw, keep))

    def pop_due(self, t_s: float, dropped_as_nan: bool = False) -> list[MocapSample]:
        """Samples whose delivery time (stamp + latency) is <= t_s, oldest first. A dropped body
        is left out, or with `dropped_as_nan` delivered with NaN pose (as QTM reports an
        untracked body), so that a receiver knows the frame is complete without waiting."""
        out = []
        while self.queue and self.queue[0][0] <= t_s + 1e-12:
            _, stamp, bodies, pos, q, keep = self.queue.popleft()
            for k, b in enumerate(bodies):
                if keep is None or keep[k]:
                    out.append(MocapSample(stamp, b, pos[k], q[k]))
                elif dropped_as_nan:
                    out.append(MocapSample(stamp, b, np.full(3, np.nan), np.full(4, np.nan)))
        return out


@dataclass(frozen=True)
class FaultSchedule:
    """Scripted faults for fault-injection tests (docs/operations.md), in *flight time*: simulated
    seconds since the stand let go (the trajectory starts about `settle_s` = 2 s later).

    - `mocap_dropout_windows`: [(start_s, duration_s)]: every rigid body missing from the MOCAP
      frames exposed in the window (dropped, or NaN poses with the node's mocap_dropped_as_nan);
    - `mavlink_blackouts`: [(drone_index, start_s, duration_s)]: that drone's MAVLink endpoint
      reads and discards everything and sends nothing (a lost radio link);
    - `thrust_limit_n`: per drone, the collective thrust the motors can really give [N]
      (0 = the description's / profile's limit): a weak battery or motor the controller does
      not know about.
    """

    mocap_dropout_windows: tuple[tuple[float, float], ...] = ()
    mavlink_blackouts: tuple[tuple[int, float, float], ...] = ()
    thrust_limit_n: tuple[float, ...] = ()

    @staticmethod
    def from_flat(
        mocap_dropout_windows: list[float] | tuple[float, ...] = (),
        mavlink_blackout: list[float] | tuple[float, ...] = (),
        thrust_limit_n: list[float] | tuple[float, ...] = (),
        n_drones: int | None = None,
    ) -> FaultSchedule:
        """From ROS parameter arrays (flat: [start, duration, ...] and [drone, start, duration,
        ...]); a bad value raises ConfigError naming the parameter."""
        w = [float(x) for x in mocap_dropout_windows]
        if len(w) % 2:
            raise ConfigError(
                f"mocap_dropout_windows: {len(w)} values, expected pairs [start_s, duration_s, ...]"
            )
        if not all(math.isfinite(x) and x >= 0 for x in w):
            raise ConfigError("mocap_dropout_windows: values must be finite and >= 0")
        b = [float(x) for x in mavlink_blackout]
        if len(b) % 3:
            raise ConfigError(
                f"mavlink_blackout: {len(b)} values, expected triples "
                "[drone_index, start_s, duration_s, ...]"
            )
        if not all(math.isfinite(x) and x >= 0 for x in b):
            raise ConfigError("mavlink_blackout: values must be finite and >= 0")
        blk = tuple((int(b[i]), b[i + 1], b[i + 2]) for i in range(0, len(b), 3))
        lim = tuple(float(x) for x in thrust_limit_n)
        if not all(math.isfinite(x) and x >= 0 for x in lim):
            raise ConfigError("thrust_limit_n: values must be finite and >= 0 (0: no override)")
        if n_drones is not None:
            for d, _, _ in blk:
                if not 0 <= d < n_drones:
                    raise ConfigError(f"mavlink_blackout: drone index {d} not in [0, {n_drones})")
            if len(lim) > n_drones:
                raise ConfigError(f"thrust_limit_n: {len(lim)} values for {n_drones} drones")
        return FaultSchedule(tuple((w[i], w[i + 1]) for i in range(0, len(w), 2)), blk, lim)

    def mocap_dropped(self, flight_t_s: float | None) -> bool:
        if flight_t_s is None:
            return False
        return any(s <= flight_t_s < s + d for s, d in self.mocap_dropout_windows)

    def link_blacked_out(self, index: int, flight_t_s: float | None) -> bool:
        if flight_t_s is None:
            return False
        return any(i == index and s <= flight_t_s < s + d for i, s, d in self.mavlink_blackouts)
