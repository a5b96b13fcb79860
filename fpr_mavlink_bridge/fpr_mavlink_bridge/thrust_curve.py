"""Collective thrust [N] <-> PX4 normalized thrust [0, 1] (SET_ATTITUDE_TARGET.thrust).

Pure Python: the relay and fpr_sim's emulated autopilot share this one implementation (the sim
turns the normalized thrust it receives back into newtons with `newtons_from_normalized`).

Model (the form of PX4's THR_MDL_FAC, with u the normalized thrust the autopilot receives):

    thrust_n(u) = max_thrust_n * rel(u_eff),  rel(u) = mdl_fac * u^2 + (1 - mdl_fac) * u

The curve is calibrated by one measured point, the hover point (hover_thrust_n at
hover_thrust_normalized, full battery), which fixes max_thrust_n = hover_thrust_n / rel(u_hover).
`mdl_fac` is the curvature left between PX4's normalized thrust and force as flown: use your
motors' factor if PX4's THR_MDL_FAC is 0, and 0 if PX4 already linearises with THR_MDL_FAC.

Optional battery-voltage compensation models a sagging battery as a smaller effective signal,
u_eff = u * V / V_full (V clamped to [battery_empty_voltage_v, battery_full_voltage_v]), so the
relay commands more u for the same force. Leave it off when PX4 compensates itself
(MC_BAT_SCALE_EN = 1), or the two compensations add up.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class ThrustCurve:
    """A thrust curve calibrated at hover. Thrusts [N], normalized thrust [-], voltages [V]."""

    hover_thrust_n: float
    hover_thrust_normalized: float
    mdl_fac: float = 0.0
    battery_compensation: bool = False
    battery_full_voltage_v: float = 12.6
    battery_empty_voltage_v: float = 10.5

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ValueError:
            return ValueError(f"thrust curve: {name} = {getattr(self, name)!r} {why}")

        if not (math.isfinite(self.hover_thrust_n) and self.hover_thrust_n > 0.0):
            raise bad("hover_thrust_n", "must be a finite thrust > 0 N")
        if not (0.0 < self.hover_thrust_normalized < 1.0):
            raise bad("hover_thrust_normalized", "must be in (0, 1)")
        if not (0.0 <= self.mdl_fac <= 1.0):
            raise bad("mdl_fac", "must be in [0, 1] (PX4 THR_MDL_FAC range)")
        if not (math.isfinite(self.battery_full_voltage_v) and self.battery_full_voltage_v > 0.0):
            raise bad("battery_full_voltage_v", "must be a finite voltage > 0 V")
        if not (0.0 < self.battery_empty_voltage_v < self.battery_full_voltage_v):
            raise bad("battery_empty_voltage_v", "must be in (0, battery_full_voltage_v)")

    # --- the model --------------------------------------------------------------------------
    def relative_thrust(self, u: float) -> float:
        """rel(u) = f u^2 + (1 - f) u: thrust / max_thrust_n for signal u in [0, 1]."""
        return self.mdl_fac * u * u + (1.0 - self.mdl_fac) * u

    def signal_for_relative_thrust(self, rel: float) -> float:
        """Inverse of `relative_thrust` on [0, 1] (the non-negative root)."""
        f = self.mdl_fac
        if f < 1e-9:
            return rel
        # Written as 2c / (b + sqrt(b^2 + 4ac)) to stay accurate when f is small.
        b = 1.0 - f
        return 2.0 * rel / (b + math.sqrt(b * b + 4.0 * f * rel))

    @property
    def max_thrust_n(self) -> float:
        """Thrust at normalized thrust 1 with a full battery [N], implied by the hover point."""
        return self.hover_thrust_n / self.relative_thrust(self.hover_thrust_normalized)

    def battery_signal_gain(self, battery_voltage_v: float = math.nan) -> float:
        """u_eff / u in (0, 1]: 1 when compensation is off or the voltage is unknown."""
        if not self.battery_compensation or not math.isfinite(battery_voltage_v):
            return 1.0
        if battery_voltage_v <= 0.0:
            return 1.0
        v = min(max(battery_voltage_v, self.battery_empty_voltage_v), self.battery_full_voltage_v)
        return v / self.battery_full_voltage_v

    # --- conversions ------------------------------------------------------------------------
    def normalized_from_newtons_unclamped(
        self, thrust_n: float, battery_voltage_v: float = math.nan
    ) -> float:
        """Normalized thrust that would give thrust_n (may leave [0, 1]); thrust_n >= 0."""
        rel = thrust_n / self.max_thrust_n
        if rel <= 0.0:
            return 0.0
        return self.signal_for_relative_thrust(rel) / self.battery_signal_gain(battery_voltage_v)

    def normalized_from_newtons(
        self, thrust_n: float, battery_voltage_v: float = math.nan
    ) -> tuple[float, bool]:
        """(normalized thrust clamped to [0, 1], saturated) for a thrust [N] along body +z."""
        if not math.isfinite(thrust_n):
            raise ValueError(f"thrust_n = {thrust_n!r} is not finite")
        u = self.normalized_from_newtons_unclamped(thrust_n, battery_voltage_v)
        if u > 1.0:
            return 1.0, True
        if thrust_n < 0.0:
            return 0.0, True
        return u, False

    def newtons_from_normalized(self, u: float, battery_voltage_v: float = math.nan) -> float:
        """Thrust [N] the drone produces at normalized thrust u (clamped to [0, 1])."""
        if not math.isfinite(u):
            raise ValueError(f"normalized thrust {u!r} is not finite")
        u = min(max(u, 0.0), 1.0)
        u_eff = u * self.battery_signal_gain(battery_voltage_v)
        return self.max_thrust_n * self.relative_thrust(u_eff)

    # --- construction -----------------------------------------------------------------------
    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], source: str = "thrust curve") -> ThrustCurve:
        """Build from a dict (e.g. the `thrust_curve:` block of thrust_curve.yaml)."""
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
        missing = {"hover_thrust_n", "hover_thrust_normalized"} - set(values)
        if missing:
            raise ValueError(f"{source}: missing key(s) {sorted(missing)}")
        kwargs: dict[str, Any] = {}
        for key, value in values.items():
            if key == "battery_compensation":
                if not isinstance(value, bool):
                    raise ValueError(f"{source}: battery_compensation must be true or false")
                kwargs[key] = value
            else:
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise ValueError(f"{source}: {key} = {value!r} is not a number")
                kwargs[key] = float(value)
        try:
            return cls(**kwargs)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None


def load_thrust_curve(path: str | Path) -> ThrustCurve:
    """Read the `thrust_curve:` block of a YAML file (config/params/thrust_curve.yaml)."""
    import yaml  # only needed here; keeps the module importable for pure-math users

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot read thrust curve file {path}: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("thrust_curve"), dict):
        raise ValueError(f"{path}: expected a top-level mapping `thrust_curve:`")
    return ThrustCurve.from_mapping(data["thrust_curve"], source=str(path))
