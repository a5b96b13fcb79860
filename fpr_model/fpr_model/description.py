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
    controller:               # optional: this robot's own controller parameters per joint
      joint_overrides: {leg1_rev: {kp: 20.0, kd: 6.0}}      # fpr_controller.gains' keys
    estimator:                # optional: this robot's own filter noise per joint
      joint_overrides: {leg1_rev: {accel_density: 0.1}}     # fpr_estimator.noise's keys

Joint axes are unit vectors in the frame the joint sits in (the mount frame for the first joint,
the previous body's tip frame after that). Each body extends along its local +x: the next joint
(or the drone's spherical joint, point O_i) sits at [length_m, 0, 0]. Joint types and the
coordinates they add (all q_dot = v for them, as the paper's v_q, eq. 1, needs):
revolute (1, rad), prismatic (1, m), universal (2, rad: about axes[0] then axes[1]),
spherical (3, rad: z, y, x angles in that order; singular at a middle angle of +-90 deg). The
registry of joint types is fpr_model.joint_types.
``{leg}`` in names is replaced by the leg's name.
"""

from __future__ import annotations

import copy
import difflib
import math
import re
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import yaml

from fpr_common.joint_overrides import CONTROLLER_KEYS, ESTIMATOR_KEYS
from fpr_model.joint_types import JOINT_TYPES, JointType, fixed_axes


class DescriptionError(ValueError):
    """A robot description is invalid. The message names the file (when known), the field's
    exact path in that file (``legs[1].drone.mass_kg``, ``defaults.leg.chain[0].joint.axis``)
    and the problem. ``path`` and ``detail`` hold the two parts."""

    def __init__(self, detail: str, *, path: str = "", source: str = "") -> None:
        self.detail, self.path, self.source = detail, path, source
        text = f"{path}: {detail}" if path else detail
        super().__init__(f"{source}: {text}" if source else text)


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
    def kind(self) -> JointType:
        """Its entry in fpr_model.joint_types.JOINT_TYPES."""
        return JOINT_TYPES[self.type]

    @property
    def dofs(self) -> int:
        return self.kind.dofs

    @property
    def linear(self) -> bool:
        """Its coordinates are translations [m] (else rotations [rad])."""
        return self.kind.linear

    @property
    def coordinate_names(self) -> list[str]:
        return [self.name + s for s in self.kind.suffixes]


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
    #: the robot's own joint overrides, {joint coordinate: {key: value}} (the `controller:` and
    #: `estimator:` blocks): applied over the parameter files' groups, under the nodes'
    #: joint_overrides parameter
    controller_joint_overrides: dict = field(default_factory=dict, repr=False)
    estimator_joint_overrides: dict = field(default_factory=dict, repr=False)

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
# parsing helpers: every error names the field's exact path in the file

AXIS_NORM_TOLERANCE = 1e-4
"""A joint axis is accepted when its norm is within this of 1 (decimals rounded for printing,
e.g. [0, 0.7071, 0.7071]) and then normalised; any other axis is refused."""


class _Reader:
    """What one parse read: every mapping handed to :func:`_get` (by path) and the keys asked
    of it, so that keys nobody asked for are refused as unknown (with the closest valid key);
    and where each merged leg field came from (``defaults.leg...`` or ``legs[i]...``)."""

    def __init__(self) -> None:
        self.mappings: dict[str, dict] = {}
        self.requested: dict[str, set[str]] = {}
        self.origins: dict[str, str | None] = {}  # merged path -> source path (None: both)

    def origin(self, path: str) -> str:
        """The path of `path` in the file: the longest recorded prefix rewritten to its
        origin; a prefix merged from both the defaults and the leg stays as it is."""
        best = ""
        for k in self.origins:
            if (path == k or path.startswith(k + ".") or path.startswith(k + "[")) and len(k) > len(
                best
            ):
                best = k
        if not best or self.origins[best] is None:
            return path
        return str(self.origins[best]) + path[len(best) :]

    def check_unknown_keys(self) -> None:
        for path, d in self.mappings.items():
            valid = self.requested.get(path, set())
            for key in d:
                if key in valid:
                    continue
                where = self.origin(_join(path, str(key)))
                close = difflib.get_close_matches(str(key), sorted(valid), n=1, cutoff=0.5)
                hint = f"did you mean {close[0]!r}? " if close else ""
                raise DescriptionError(
                    f"unknown key ({hint}valid keys here: {', '.join(sorted(valid))})",
                    path=where,
                )


_READER: ContextVar[_Reader | None] = ContextVar("_READER", default=None)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _merge_tracked(base: dict, over: dict, base_path: str, over_path: str, path: str) -> dict:
    """Deep merge of `over` into `base` (lists and scalars replace), recording in the reader
    where each merged path comes from."""
    reader = _READER.get()
    out: dict = {}
    for k in {**base, **over}:
        kp = _join(path, str(k))
        in_b, in_o = k in base, k in over
        if in_b and in_o and isinstance(base[k], dict) and isinstance(over[k], dict):
            out[k] = _merge_tracked(
                base[k], over[k], _join(base_path, str(k)), _join(over_path, str(k)), kp
            )
            origin = None
        elif in_o:
            out[k] = copy.deepcopy(over[k])
            origin = _join(over_path, str(k))
        else:
            out[k] = copy.deepcopy(base[k])
            origin = _join(base_path, str(k))
        if reader is not None:
            reader.origins[kp] = origin
    return out


def _get(d: Any, key: str, path: str, default: Any = ...) -> Any:
    if not isinstance(d, dict):
        raise DescriptionError(f"expected a mapping, got {type(d).__name__}", path=path)
    reader = _READER.get()
    if reader is not None:
        reader.mappings.setdefault(path, d)
        reader.requested.setdefault(path, set()).add(key)
    if key not in d:
        if default is ...:
            close = difflib.get_close_matches(key, [str(k) for k in d], n=1, cutoff=0.5)
            hint = f" (found {close[0]!r}: a typo?)" if close else ""
            raise DescriptionError(f"missing required field{hint}", path=_join(path, key))
        return default
    return d[key]


def _float(v: Any, path: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise DescriptionError(f"expected a number, got {v!r}", path=path)
    x = float(v)
    if not math.isfinite(x):
        raise DescriptionError(f"must be finite, got {v!r}", path=path)
    if positive and x <= 0.0:
        raise DescriptionError(f"must be > 0, got {x}", path=path)
    if nonneg and x < 0.0:
        raise DescriptionError(f"must be >= 0, got {x}", path=path)
    return x


def _vec(v: Any, n: int, path: str) -> np.ndarray:
    if not isinstance(v, list | tuple) or len(v) != n:
        raise DescriptionError(f"expected a list of {n} numbers, got {v!r}", path=path)
    return np.array([_float(x, f"{path}[{i}]") for i, x in enumerate(v)])


def _unit(v: Any, path: str) -> np.ndarray:
    a = _vec(v, 3, path)
    nrm = float(np.linalg.norm(a))
    if abs(nrm - 1.0) > AXIS_NORM_TOLERANCE:
        unit = ", ".join(f"{x:.8g}" for x in a / nrm) if nrm > 1e-9 else "?"
        raise DescriptionError(
            f"an axis must be a unit vector, got norm {nrm:.6g} (the unit vector along it: "
            f"[{unit}])",
            path=path,
        )
    return a / nrm


def _inertia(v: Any, path: str) -> np.ndarray:
    if isinstance(v, dict):
        ixx, iyy, izz = (_float(_get(v, k, path), _join(path, k)) for k in ("ixx", "iyy", "izz"))
        ixy, ixz, iyz = (
            _float(_get(v, k, path, 0.0), _join(path, k)) for k in ("ixy", "ixz", "iyz")
        )
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    elif isinstance(v, list | tuple) and len(v) == 3:
        inertia = np.array([_vec(row, 3, f"{path}[{i}]") for i, row in enumerate(v)])
    else:
        raise DescriptionError("expected a 3x3 list or {ixx, iyy, izz, ...}", path=path)
    if not np.allclose(inertia, inertia.T, atol=1e-12):
        raise DescriptionError("inertia matrix must be symmetric", path=path)
    eig = np.linalg.eigvalsh(inertia)
    if eig.min() <= 0.0:
        raise DescriptionError(
            f"inertia matrix must be positive definite (eigenvalues {eig.tolist()})", path=path
        )
    # triangle inequality of principal moments: a physical body satisfies it
    if eig[0] + eig[1] < eig[2] * (1 - 1e-9):
        raise DescriptionError(
            f"principal moments {eig.tolist()} violate the triangle inequality", path=path
        )
    return inertia


def rpy_to_matrix(rpy_rad: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) for rpy = (roll, pitch, yaw) [rad]."""
    return np.asarray(pin.rpy.rpyToMatrix(*(float(a) for a in rpy_rad)))


def _name(d: Any, path: str, leg: str) -> str:
    raw = _get(d, "name", path)
    if not isinstance(raw, str | int) or isinstance(raw, bool) or str(raw) == "":
        raise DescriptionError(f"expected a non-empty name, got {raw!r}", path=_join(path, "name"))
    try:
        return str(raw).format(leg=leg)
    except (KeyError, IndexError, ValueError) as exc:
        raise DescriptionError(
            f"bad name template {raw!r} (only {{leg}} is replaced): {exc}",
            path=_join(path, "name"),
        ) from exc


def _body(d: Any, path: str, leg: str) -> InertialBody:
    name = _name(d, path, leg)
    length = _float(_get(d, "length_m", path, 0.0), f"{path}.length_m", nonneg=True)
    mass = _float(_get(d, "mass_kg", path), f"{path}.mass_kg", positive=True)
    com = _vec(_get(d, "com_m", path, [length / 2.0, 0.0, 0.0]), 3, f"{path}.com_m")
    inertia = _inertia(_get(d, "inertia_kg_m2", path), f"{path}.inertia_kg_m2")
    return InertialBody(name, mass, com, inertia, length)


def _joint(d: Any, path: str, leg: str) -> JointSpec:
    name = _name(d, path, leg)
    jtype = _get(d, "type", path)
    if not isinstance(jtype, str) or jtype not in JOINT_TYPES:
        raise DescriptionError(
            f"unknown joint type {jtype!r} (expected one of {sorted(JOINT_TYPES)})",
            path=f"{path}.type",
        )
    kind = JOINT_TYPES[jtype]
    if kind.fixed_axes is not None:
        axes = fixed_axes(kind)
    elif kind.dofs == 1:
        axes = (_unit(_get(d, "axis", path), f"{path}.axis"),)
    else:
        raw = _get(d, "axes", path)
        if not isinstance(raw, list) or len(raw) != kind.dofs:
            count = {2: "two", 3: "three"}.get(kind.dofs, str(kind.dofs))
            raise DescriptionError(f"a {jtype} joint needs {count} axes", path=f"{path}.axes")
        axes = tuple(_unit(a, f"{path}.axes[{i}]") for i, a in enumerate(raw))
        for i in range(len(axes)):
            for k in range(i + 1, len(axes)):
                if abs(float(axes[i] @ axes[k])) > 1.0 - 1e-6:
                    which = "the two axes" if kind.dofs == 2 else f"axes {i} and {k}"
                    raise DescriptionError(
                        f"{which} of a {jtype} joint are parallel", path=f"{path}.axes"
                    )
    return JointSpec(name, jtype, axes)


def _drone(d: Any, path: str, leg: str) -> DroneSpec:
    name = _name(d, path, leg)
    max_t = _float(_get(d, "max_thrust_n", path), f"{path}.max_thrust_n", positive=True)
    min_t = _float(_get(d, "min_thrust_n", path, 0.0), f"{path}.min_thrust_n", nonneg=True)
    if min_t >= max_t:
        raise DescriptionError(f"must be below max_thrust_n ({max_t})", path=f"{path}.min_thrust_n")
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


_MOUNT_POLAR = ("radius_m", "azimuth_deg", "height_m")
_MOUNT_CARTESIAN = ("position_m", "rpy_deg")


def _mount(d: Any, path: str) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(d, dict):
        raise DescriptionError(f"expected a mapping, got {type(d).__name__}", path=path)
    polar = [k for k in _MOUNT_POLAR if k in d]
    cartesian = [k for k in _MOUNT_CARTESIAN if k in d]
    if polar and cartesian:
        raise DescriptionError(
            f"give either {{{', '.join(_MOUNT_POLAR)}}} or {{{', '.join(_MOUNT_CARTESIAN)}}}, "
            f"not both (found {', '.join(polar + cartesian)})",
            path=path,
        )
    if polar:
        r = _float(_get(d, "radius_m", path), f"{path}.radius_m", nonneg=True)
        az = math.radians(_float(_get(d, "azimuth_deg", path), f"{path}.azimuth_deg"))
        h = _float(_get(d, "height_m", path, 0.0), f"{path}.height_m")
        pos = np.array([r * math.cos(az), r * math.sin(az), h])
        rot = rpy_to_matrix(np.array([0.0, 0.0, az]))
        return pos, rot
    pos = _vec(_get(d, "position_m", path), 3, f"{path}.position_m")
    rpy = np.radians(_vec(_get(d, "rpy_deg", path, [0, 0, 0]), 3, f"{path}.rpy_deg"))
    return pos, rpy_to_matrix(rpy)


def parse_description(data: Any, source: str = "<memory>") -> RobotDescription:
    """Validate a description already loaded from YAML; raise DescriptionError naming the file,
    the field's path and the problem. Keys the parser does not read are refused (with the
    closest valid key). Nothing else escapes: a structure the field checks did not foresee is
    reported as DescriptionError too."""
    reader = _Reader()
    token = _READER.set(reader)
    try:
        desc = _parse_description(data, source)
        reader.check_unknown_keys()
        return desc
    except DescriptionError as exc:
        if exc.source:
            raise
        raise DescriptionError(exc.detail, path=reader.origin(exc.path), source=source) from exc
    except (KeyError, TypeError, IndexError, AttributeError, ValueError) as exc:
        raise DescriptionError(
            f"malformed description ({type(exc).__name__}: {exc})", source=source
        ) from exc
    finally:
        _READER.reset(token)


def keys_read(data: Any) -> set[str]:
    """Every key path the parser reads from a valid description, lists and override joints
    generalised (``legs[].chain[].joint.axis``, ``controller.joint_overrides.<joint>.kp``):
    the schema that docs/robot_description.md's table states."""
    reader = _Reader()
    token = _READER.set(reader)
    try:
        _parse_description(data, "<memory>")
    finally:
        _READER.reset(token)
    return {
        re.sub(
            r"^(\w+)\.joint_overrides\.[^.]+\.",
            r"\1.joint_overrides.<joint>.",
            re.sub(r"\[\d+\]", "[]", _join(path, key)),
        )
        for path, keys in reader.requested.items()
        for key in keys
    }


#: the description's blocks of per-joint overrides and the keys each accepts
OVERRIDE_BLOCKS = {"controller": CONTROLLER_KEYS, "estimator": ESTIMATOR_KEYS}
_ABSENT = object()


def _joint_overrides(data: dict, block: str, joint_names: list[str]) -> dict:
    """`<block>.joint_overrides`: {joint coordinate of THIS robot: {key: number}}; an unknown
    joint or key is refused with the closest valid one."""
    path = f"{block}.joint_overrides"
    raw = _get(_get(data, block, "", {}) or {}, "joint_overrides", block, {}) or {}
    if not isinstance(raw, dict):
        raise DescriptionError("expected a mapping joint coordinate -> {key: value}", path=path)
    out: dict[str, dict[str, float]] = {}
    for joint, values in raw.items():
        jp = _join(path, str(joint))
        if joint not in joint_names:
            close = difflib.get_close_matches(str(joint), joint_names, n=1, cutoff=0.5)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise DescriptionError(
                f"unknown joint coordinate ({hint}this robot's: {', '.join(joint_names)})",
                path=jp,
            )
        if not isinstance(values, dict):
            keys = ", ".join(OVERRIDE_BLOCKS[block])
            raise DescriptionError(f"expected a mapping of {keys} to numbers", path=jp)
        out[joint] = {}
        for key in OVERRIDE_BLOCKS[block]:
            v = _get(values, key, jp, _ABSENT)
            if v is not _ABSENT:
                out[joint][key] = _float(v, _join(jp, key))
    return out


def _chain(raw_chain: Any, path: str, lname: str) -> list[ChainElement]:
    """A leg's chain of joint + body elements, its last body with a length."""
    if not isinstance(raw_chain, list) or not raw_chain:
        raise DescriptionError("expected a non-empty list of joint+body", path=f"{path}.chain")
    chain = []
    for k, el in enumerate(raw_chain):
        ep = f"{path}.chain[{k}]"
        joint = _joint(_get(el, "joint", ep), f"{ep}.joint", lname)
        body = _body(_get(el, "body", ep), f"{ep}.body", lname)
        rpy = np.radians(
            _vec(_get(el, "placement_rpy_deg", ep, [0, 0, 0]), 3, f"{ep}.placement_rpy_deg")
        )
        chain.append(ChainElement(joint, body, rpy))
    if chain[-1].body.length_m <= 0.0:
        raise DescriptionError(
            "the last body needs a length > 0",
            path=f"{path}.chain[{len(chain) - 1}].body.length_m",
        )
    return chain


def _parse_description(data: Any, source: str) -> RobotDescription:
    if not isinstance(data, dict):
        raise DescriptionError("the description must be a YAML mapping")
    name = str(_get(data, "name", ""))
    g = _float(_get(data, "gravity_m_s2", "", 9.81), "gravity_m_s2", nonneg=True)
    pd = _get(data, "platform", "")
    platform = InertialBody(
        name="platform",
        mass_kg=_float(_get(pd, "mass_kg", "platform"), "platform.mass_kg", positive=True),
        com_m=_vec(_get(pd, "com_m", "platform", [0, 0, 0]), 3, "platform.com_m"),
        inertia_kg_m2=_inertia(_get(pd, "inertia_kg_m2", "platform"), "platform.inertia_kg_m2"),
    )
    defaults = _get(data, "defaults", "", {}) or {}
    leg_default = _get(defaults, "leg", "defaults", {}) or {}
    if not isinstance(leg_default, dict):
        raise DescriptionError("expected a mapping", path="defaults.leg")
    raw_legs = _get(data, "legs", "")
    if not isinstance(raw_legs, list) or not raw_legs:
        raise DescriptionError("expected a non-empty list of legs", path="legs")
    legs = []
    seen: set[str] = set()
    for i, raw in enumerate(raw_legs):
        path = f"legs[{i}]"
        if not isinstance(raw, dict):
            raise DescriptionError("expected a mapping", path=path)
        ld = _merge_tracked(leg_default, raw, "defaults.leg", path, path)
        lname = _name(ld, path, "")
        pos, rot = _mount(_get(ld, "mount", path), f"{path}.mount")
        chain = _chain(_get(ld, "chain", path), path, lname)
        drone = _drone(_get(ld, "drone", path), f"{path}.drone", lname)
        leg = LegSpec(lname, pos, rot, tuple(chain), drone)
        for n in [lname, drone.name, *leg.coordinate_names]:
            if n in seen:
                raise DescriptionError(f"name {n!r} is used twice", path=path)
            seen.add(n)
        legs.append(leg)

    n_joints = sum(len(leg.coordinate_names) for leg in legs)
    if 3 * len(legs) < 6 + n_joints:
        raise DescriptionError(
            f"robot {name!r}: under-actuated, 3n = {3 * len(legs)} < n_q = {6 + n_joints} "
            "(the paper's model needs rank(J) = n_q)",
            path="legs",
        )
    nom = _get(data, "nominal", "", {}) or {}
    nom_pos = _vec(
        _get(nom, "platform_position_m", "nominal", [0, 0, 1]), 3, "nominal.platform_position_m"
    )
    nom_rpy = np.radians(
        _vec(_get(nom, "platform_rpy_deg", "nominal", [0, 0, 0]), 3, "nominal.platform_rpy_deg")
    )
    nom_q = _get(nom, "joint_positions_deg", "nominal", [0.0] * n_joints)
    nom_q = np.radians(_vec(nom_q, n_joints, "nominal.joint_positions_deg"))
    joint_names = [n for leg in legs for n in leg.coordinate_names]
    overrides = {b: _joint_overrides(data, b, joint_names) for b in OVERRIDE_BLOCKS}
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
        controller_joint_overrides=overrides["controller"],
        estimator_joint_overrides=overrides["estimator"],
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
        raise DescriptionError(f"not valid YAML: {exc}", source=str(p)) from exc
    return parse_description(data, source=str(p))
