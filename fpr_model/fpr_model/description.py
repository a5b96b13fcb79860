"""Robot description: one YAML file per robot, the single source of truth for the model, the
simulator and the controller.

Format (see config/robots/*.yaml for commented examples)::

    name: 3dsr
    gravity_m_s2: 9.81
    platform: {mass_kg, com_m: [x,y,z], inertia_kg_m2: [[3x3]] | {ixx, iyy, izz, ixy, ixz, iyz}}
    defaults:                 # deep-merged into every entry of `legs` (optional)
      leg: {...}
    legs:
      - name: leg1
        mount: {radius_m, azimuth_deg, height_m}   # A_i; frame yawed by azimuth (x radial out)
          # or {position_m: [x,y,z], rpy_deg: [r,p,y]} in the platform frame
        chain:                # passive joints from the platform outwards, each followed by a body
          - joint: {name: "{leg}_rev", type: revolute, axis: [0, 1, 0]}
            body: {name: "{leg}_link", mass_kg, length_m, com_m, inertia_kg_m2}
        drone: {name, mass_kg, inertia_kg_m2, max_thrust_n, min_thrust_n, com_offset_m,
                arm_length_m, rotor_diameter_m, yaw_moment_coefficient_m}
    nominal: {platform_position_m, platform_rpy_deg, joint_positions_deg}   # optional

Joint axes are unit vectors in the frame the joint sits in (the mount frame for the first joint,
the previous body's tip frame after that). Each body extends along its local +x: the next joint
(or the drone's spherical joint, point O_i) sits at [length_m, 0, 0]. Joint types and the
coordinates they add (all q_dot = v for them, as the paper's v_q, eq. 1, needs):
revolute (1, rad), prismatic (1, m), universal (2, rad: about axes[0] then axes[1]),
spherical (3, rad: z, y, x angles in that order; singular at a middle angle of +-90 deg).
``{leg}`` in names is replaced by the leg's name.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import yaml

JOINT_DOFS = {"revolute": 1, "prismatic": 1, "universal": 2, "spherical": 3}


class DescriptionError(ValueError):
    """A robot description is invalid; the message names the offending field."""


@dataclass(frozen=True)
class InertialBody:
    """Rigid body inertial parameters: mass [kg], CoM [m] and inertia about the CoM [kg m^2],
    both in the body's own frame."""

    name: str
    mass_kg: float
    com_m: np.ndarray
    inertia_kg_m2: np.ndarray
    length_m: float = 0.0


@dataclass(frozen=True)
class JointSpec:
    """One passive joint. `axes` are unit vectors (one per coordinate) in the joint's frame."""

    name: str
    type: str
    axes: tuple[np.ndarray, ...]

    @property
    def dofs(self) -> int:
        return JOINT_DOFS[self.type]

    @property
    def coordinate_names(self) -> list[str]:
        if self.dofs == 1:
            return [self.name]
        suffix = {"universal": ("_a", "_b"), "spherical": ("_z", "_y", "_x")}[self.type]
        return [self.name + s for s in suffix]


@dataclass(frozen=True)
class ChainElement:
    joint: JointSpec
    body: InertialBody
    placement_rpy_rad: np.ndarray  # rotation of the joint frame relative to the previous frame


@dataclass(frozen=True)
class DroneSpec:
    """A drone attached by a spherical joint at its leg's tip O_i.

    com_offset_m: position of the drone CoM relative to the spherical-joint centre, drone body
    frame (FLU) [m]; the model assumes 0 (paper section 2.1), the simulator may not.
    yaw_moment_coefficient_m: rotor drag moment per newton of thrust [N m / N].
    """

    name: str
    mass_kg: float
    inertia_kg_m2: np.ndarray
    max_thrust_n: float
    min_thrust_n: float
    com_offset_m: np.ndarray
    arm_length_m: float
    rotor_diameter_m: float
    yaw_moment_coefficient_m: float


@dataclass(frozen=True)
class LegSpec:
    name: str
    mount_position_m: np.ndarray  # A_i in the platform frame
    mount_rotation: np.ndarray  # 3x3, mount frame in the platform frame
    chain: tuple[ChainElement, ...]
    drone: DroneSpec

    @property
    def coordinate_names(self) -> list[str]:
        return [n for el in self.chain for n in el.joint.coordinate_names]


@dataclass(frozen=True)
class RobotDescription:
    """Validated robot description. Build with :func:`load_description` or
    :func:`parse_description`."""

    name: str
    gravity_m_s2: float
    platform: InertialBody
    legs: tuple[LegSpec, ...]
    nominal_platform_position_m: np.ndarray
    nominal_platform_rpy_rad: np.ndarray
    nominal_joint_positions: np.ndarray
    source: str = ""
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_drones(self) -> int:
        return len(self.legs)

    @property
    def n_joint_coordinates(self) -> int:
        return sum(len(leg.coordinate_names) for leg in self.legs)

    @property
    def n_q(self) -> int:
        """Degrees of freedom of the passive architecture (paper section 2.1)."""
        return 6 + self.n_joint_coordinates

    @property
    def joint_names(self) -> list[str]:
        return [n for leg in self.legs for n in leg.coordinate_names]

    @property
    def drones(self) -> list[DroneSpec]:
        return [leg.drone for leg in self.legs]


# --------------------------------------------------------------------------------------------
# parsing helpers: every error names the field path


def _deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _get(d: Any, key: str, path: str, default: Any = ...) -> Any:
    if not isinstance(d, dict):
        raise DescriptionError(f"{path}: expected a mapping, got {type(d).__name__}")
    if key not in d:
        if default is ...:
            raise DescriptionError(f"{path}.{key}: missing required field")
        return default
    return d[key]


def _float(v: Any, path: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise DescriptionError(f"{path}: expected a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise DescriptionError(f"{path}: must be finite, got {v!r}")
    if positive and x <= 0.0:
        raise DescriptionError(f"{path}: must be > 0, got {x}")
    if nonneg and x < 0.0:
        raise DescriptionError(f"{path}: must be >= 0, got {x}")
    return x


def _vec(v: Any, n: int, path: str) -> np.ndarray:
    if not isinstance(v, list | tuple) or len(v) != n:
        raise DescriptionError(f"{path}: expected a list of {n} numbers, got {v!r}")
    return np.array([_float(x, f"{path}[{i}]") for i, x in enumerate(v)])


def _unit(v: Any, path: str) -> np.ndarray:
    a = _vec(v, 3, path)
    nrm = np.linalg.norm(a)
    if nrm < 1e-9:
        raise DescriptionError(f"{path}: axis must be non-zero")
    return a / nrm


def _inertia(v: Any, path: str) -> np.ndarray:
    if isinstance(v, dict):
        keys = ("ixx", "iyy", "izz")
        for k in keys:
            if k not in v:
                raise DescriptionError(f"{path}.{k}: missing required field")
        ixx, iyy, izz = (_float(v[k], f"{path}.{k}") for k in keys)
        ixy, ixz, iyz = (_float(v.get(k, 0.0), f"{path}.{k}") for k in ("ixy", "ixz", "iyz"))
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    elif isinstance(v, list | tuple) and len(v) == 3:
        inertia = np.array([_vec(row, 3, f"{path}[{i}]") for i, row in enumerate(v)])
    else:
        raise DescriptionError(f"{path}: expected a 3x3 list or {{ixx, iyy, izz, ...}}")
    if not np.allclose(inertia, inertia.T, atol=1e-12):
        raise DescriptionError(f"{path}: inertia matrix must be symmetric")
    eig = np.linalg.eigvalsh(inertia)
    if eig.min() <= 0.0:
        raise DescriptionError(
            f"{path}: inertia matrix must be positive definite (eigenvalues {eig.tolist()})"
        )
    # triangle inequality of principal moments: a physical body satisfies it
    if eig[0] + eig[1] < eig[2] * (1 - 1e-9):
        raise DescriptionError(
            f"{path}: principal moments {eig.tolist()} violate the triangle inequality"
        )
    return inertia


def rpy_to_matrix(rpy_rad: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) for rpy = (roll, pitch, yaw) [rad]."""
    return np.asarray(pin.rpy.rpyToMatrix(*(float(a) for a in rpy_rad)))


def _body(d: Any, path: str, leg: str) -> InertialBody:
    name = str(_get(d, "name", path)).format(leg=leg)
    length = _float(_get(d, "length_m", path, 0.0), f"{path}.length_m", nonneg=True)
    mass = _float(_get(d, "mass_kg", path), f"{path}.mass_kg", positive=True)
    com = _vec(_get(d, "com_m", path, [length / 2.0, 0.0, 0.0]), 3, f"{path}.com_m")
    inertia = _inertia(_get(d, "inertia_kg_m2", path), f"{path}.inertia_kg_m2")
    return InertialBody(name, mass, com, inertia, length)


def _joint(d: Any, path: str, leg: str) -> JointSpec:
    name = str(_get(d, "name", path)).format(leg=leg)
    jtype = _get(d, "type", path)
    if jtype not in JOINT_DOFS:
        raise DescriptionError(
            f"{path}.type: unknown joint type {jtype!r} (expected one of {sorted(JOINT_DOFS)})"
        )
    if jtype in ("revolute", "prismatic"):
        axes = (_unit(_get(d, "axis", path), f"{path}.axis"),)
    elif jtype == "universal":
        raw = _get(d, "axes", path)
        if not isinstance(raw, list) or len(raw) != 2:
            raise DescriptionError(f"{path}.axes: a universal joint needs two axes")
        axes = tuple(_unit(a, f"{path}.axes[{i}]") for i, a in enumerate(raw))
        if abs(float(axes[0] @ axes[1])) > 1.0 - 1e-6:
            raise DescriptionError(f"{path}.axes: the two axes of a universal joint are parallel")
    else:  # spherical: z, y, x of its own frame
        axes = (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    return JointSpec(name, jtype, axes)


def _drone(d: Any, path: str, leg: str) -> DroneSpec:
    name = str(_get(d, "name", path)).format(leg=leg)
    max_t = _float(_get(d, "max_thrust_n", path), f"{path}.max_thrust_n", positive=True)
    min_t = _float(_get(d, "min_thrust_n", path, 0.0), f"{path}.min_thrust_n", nonneg=True)
    if min_t >= max_t:
        raise DescriptionError(f"{path}.min_thrust_n: must be below max_thrust_n ({max_t})")
    return DroneSpec(
        name=name,
        mass_kg=_float(_get(d, "mass_kg", path), f"{path}.mass_kg", positive=True),
        inertia_kg_m2=_inertia(_get(d, "inertia_kg_m2", path), f"{path}.inertia_kg_m2"),
        max_thrust_n=max_t,
        min_thrust_n=min_t,
        com_offset_m=_vec(_get(d, "com_offset_m", path, [0, 0, 0]), 3, f"{path}.com_offset_m"),
        arm_length_m=_float(
            _get(d, "arm_length_m", path, 0.225), f"{path}.arm_length_m", positive=True
        ),
        rotor_diameter_m=_float(
            _get(d, "rotor_diameter_m", path, 0.2), f"{path}.rotor_diameter_m", positive=True
        ),
        yaw_moment_coefficient_m=_float(
            _get(d, "yaw_moment_coefficient_m", path, 0.016),
            f"{path}.yaw_moment_coefficient_m",
            positive=True,
        ),
    )


def _mount(d: Any, path: str) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(d, dict) and "radius_m" in d:
        r = _float(d["radius_m"], f"{path}.radius_m", nonneg=True)
        az = math.radians(_float(_get(d, "azimuth_deg", path), f"{path}.azimuth_deg"))
        h = _float(d.get("height_m", 0.0), f"{path}.height_m")
        pos = np.array([r * math.cos(az), r * math.sin(az), h])
        rot = rpy_to_matrix(np.array([0.0, 0.0, az]))
        return pos, rot
    pos = _vec(_get(d, "position_m", path), 3, f"{path}.position_m")
    rpy = np.radians(_vec(_get(d, "rpy_deg", path, [0, 0, 0]), 3, f"{path}.rpy_deg"))
    return pos, rpy_to_matrix(rpy)


def parse_description(data: Any, source: str = "<memory>") -> RobotDescription:
    """Validate a description already loaded from YAML; raise DescriptionError naming the field.
    Nothing else escapes: a structure the field checks did not foresee (a list where a mapping
    belongs, a bad name template, ...) is reported as DescriptionError too."""
    try:
        return _parse_description(data, source)
    except DescriptionError:
        raise
    except (KeyError, TypeError, IndexError, AttributeError, ValueError) as exc:
        raise DescriptionError(
            f"{source}: malformed description ({type(exc).__name__}: {exc})"
        ) from exc


def _parse_description(data: Any, source: str) -> RobotDescription:
    if not isinstance(data, dict):
        raise DescriptionError(f"{source}: the description must be a YAML mapping")
    name = str(_get(data, "name", "robot"))
    g = _float(_get(data, "gravity_m_s2", "robot", 9.81), "gravity_m_s2", nonneg=True)
    pd = _get(data, "platform", "robot")
    platform = InertialBody(
        name="platform",
        mass_kg=_float(_get(pd, "mass_kg", "platform"), "platform.mass_kg", positive=True),
        com_m=_vec(_get(pd, "com_m", "platform", [0, 0, 0]), 3, "platform.com_m"),
        inertia_kg_m2=_inertia(_get(pd, "inertia_kg_m2", "platform"), "platform.inertia_kg_m2"),
    )
    defaults = _get(data, "defaults", "robot", {}) or {}
    leg_default = _get(defaults, "leg", "defaults", {}) or {}
    raw_legs = _get(data, "legs", "robot")
    if not isinstance(raw_legs, list) or not raw_legs:
        raise DescriptionError("legs: expected a non-empty list of legs")
    legs = []
    seen: set[str] = set()
    for i, raw in enumerate(raw_legs):
        path = f"legs[{i}]"
        if not isinstance(raw, dict):
            raise DescriptionError(f"{path}: expected a mapping")
        ld = _deep_merge(leg_default, raw)
        lname = str(_get(ld, "name", path))
        pos, rot = _mount(_get(ld, "mount", path), f"{path}.mount")
        raw_chain = _get(ld, "chain", path)
        if not isinstance(raw_chain, list) or not raw_chain:
            raise DescriptionError(f"{path}.chain: expected a non-empty list of joint+body")
        chain = []
        for k, el in enumerate(raw_chain):
            ep = f"{path}.chain[{k}]"
            joint = _joint(_get(el, "joint", ep), f"{ep}.joint", lname)
            body = _body(_get(el, "body", ep), f"{ep}.body", lname)
            rpy = np.radians(_vec(_get(el, "placement_rpy_deg", ep, [0, 0, 0]), 3, f"{ep}.rpy"))
            chain.append(ChainElement(joint, body, rpy))
        if chain[-1].body.length_m <= 0.0:
            raise DescriptionError(f"{path}.chain[-1].body.length_m: the last body needs a length")
        drone = _drone(_get(ld, "drone", path), f"{path}.drone", lname)
        leg = LegSpec(lname, pos, rot, tuple(chain), drone)
        for n in [lname, drone.name, *leg.coordinate_names]:
            if n in seen:
                raise DescriptionError(f"{path}: name {n!r} is used twice")
            seen.add(n)
        legs.append(leg)

    n_joints = sum(len(leg.coordinate_names) for leg in legs)
    if 3 * len(legs) < 6 + n_joints:
        raise DescriptionError(
            f"robot {name!r}: under-actuated, 3n = {3 * len(legs)} < n_q = {6 + n_joints} "
            "(the paper's model needs rank(J) = n_q)"
        )
    nom = _get(data, "nominal", "robot", {}) or {}
    nom_pos = _vec(_get(nom, "platform_position_m", "nominal", [0, 0, 1]), 3, "nominal.position")
    nom_rpy = np.radians(_vec(_get(nom, "platform_rpy_deg", "nominal", [0, 0, 0]), 3, "nominal"))
    nom_q = _get(nom, "joint_positions_deg", "nominal", [0.0] * n_joints)
    nom_q = np.radians(_vec(nom_q, n_joints, "nominal.joint_positions_deg"))
    desc = RobotDescription(
        name=name,
        gravity_m_s2=g,
        platform=platform,
        legs=tuple(legs),
        nominal_platform_position_m=nom_pos,
        nominal_platform_rpy_rad=nom_rpy,
        nominal_joint_positions=nom_q,
        source=source,
        raw=data,
    )
    return desc


def config_dir() -> Path:
    """The config/ directory: the source tree's when running from a checkout, else the installed
    share/fpr_config of the fpr_config package."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "config" / "robots"
        if cand.is_dir() and (parent / "config" / "package.xml").is_file():
            return parent / "config"
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("fpr_config"))
    except Exception as exc:  # PackageNotFoundError or ament_index missing
        raise FileNotFoundError(
            "cannot find the fpr config directory (no source checkout, fpr_config not installed)"
        ) from exc


def resolve_config_path(path: str | Path, subdir: str = "robots") -> Path:
    """An existing file path as given, else `config/<subdir>/<path>` (with .yaml appended if
    missing), so that parameters can name a robot as "3dsr" or as a full path."""
    p = Path(path).expanduser()
    if p.is_file():
        return p
    base = config_dir() / subdir
    for cand in (base / p, base / f"{p}.yaml"):
        if cand.is_file():
            return cand
    raise FileNotFoundError(f"no such file: {path} (also looked in {base})")


def load_description(path: str | Path) -> RobotDescription:
    """Load and validate a robot description YAML (a path, or a name under config/robots)."""
    p = resolve_config_path(path, "robots")
    try:
        data = yaml.safe_load(p.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise DescriptionError(f"{p}: not valid YAML: {exc}") from exc
    return parse_description(data, source=str(p))
