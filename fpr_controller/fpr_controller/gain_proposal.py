"""Gains proposed for a robot description: the tuning procedure of docs/controller.md ("Gain
tuning") as a tool.

Under the computed-torque law (eq. 28-29, exact model) every coordinate's error obeys
    e''' + K_d e'' + K_p' e' + K_i' e = 0,
with K_p' = K_p, K_i' = K_i for positions and joints and K_p' = K_p / 2, K_i' = K_i / 2 for the
orientation (eq. 25's error is half the rotation vector). Placing the three poles at -a:
K_d = 3 a, K_p' = 3 a^2, K_i' = a^3. Per coordinate group the tool takes the largest a that
two limits allow:

- the drones' attitude loop: the force direction follows its set-point like a first-order lag
  tau (1 / MC_ROLL_P, 0.15 s); the outer poles stay `lag_ratio` of 1 / tau (0.375: a = 2.5 rad/s
  for 0.15 s, the value the 3-DSR's tuning started from);
- the thrust margin, on the model at its nominal pose: an error step of `step` in any one
  coordinate of the group asks the drones for J^-T M K_p' step more force (J^+ form, eq. 30,
  when 3n > n_q); that increase stays within `margin_share` of the smallest hover margin
  (max_thrust - hover thrust) of any drone.

CLI: ``fpr_propose_gains --robot 4dsr [--attitude-lag-s 0.15] [--step-m 0.05] [--step-deg 5]
[--margin-share 0.5]`` prints the proposal as controller.yaml lines.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass

import numpy as np

from fpr_controller.gains import GROUPS
from fpr_model.model import FprModel


@dataclass(frozen=True)
class GroupProposal:
    group: str
    pole_rad_s: float  # a: the triple pole at -a
    limited_by: str  # "attitude lag" | "thrust margin"
    thrust_pole_rad_s: float  # the a the thrust margin alone would allow
    kp: float
    kd: float
    ki: float


def _group_slices(n_q: int) -> dict[str, slice]:
    return {"position": slice(0, 3), "orientation": slice(3, 6), "joints": slice(6, n_q)}


def force_sensitivity(model: FprModel) -> np.ndarray:
    """(n_q,) largest drone force change per unit generalised acceleration of each coordinate
    at the nominal pose [N per m/s^2 | rad/s^2]: max_i |(J^-T M)_i,k| (J^+ when 3n > n_q)."""
    q0 = model.nominal_configuration()
    ev = model.evaluate(q0, np.zeros(model.n_q))
    jt_inv = np.linalg.pinv(ev.J.T)  # (3n, n_q); J^-T when square
    d = jt_inv @ ev.M
    return np.array(
        [np.linalg.norm(d[:, k].reshape(model.n, 3), axis=1).max() for k in range(model.n_q)]
    )


def hover_margin_n(model: FprModel) -> float:
    """Smallest max_thrust - hover thrust over the drones at the nominal pose [N]."""
    q0 = model.nominal_configuration()
    ev = model.evaluate(q0, np.zeros(model.n_q))
    f = model.inverse_dynamics(ev, np.zeros(model.n_q))
    thrust = np.linalg.norm(np.asarray(f).reshape(model.n, 3), axis=1)
    return float(np.min(model.max_thrust_n - thrust))


def propose(
    model: FprModel,
    *,
    attitude_lag_s: float = 0.15,
    lag_ratio: float = 0.375,
    step_m: float = 0.05,
    step_rad: float = math.radians(5.0),
    margin_share: float = 0.5,
) -> list[GroupProposal]:
    """One proposal per coordinate group (see the module docstring)."""
    for name, v in (
        ("attitude_lag_s", attitude_lag_s),
        ("lag_ratio", lag_ratio),
        ("step_m", step_m),
        ("step_rad", step_rad),
        ("margin_share", margin_share),
    ):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"{name} must be finite and > 0, got {v}")
    margin = hover_margin_n(model)
    if margin <= 0.0:
        raise ValueError(f"the robot cannot hover at its nominal pose (margin {margin:.2f} N)")
    sens = force_sensitivity(model)
    a_lag = lag_ratio / attitude_lag_s
    out = []
    for group, sl in _group_slices(model.n_q).items():
        step = step_m if group == "position" else step_rad
        # K_p' step sens <= share margin, K_p' = 3 a^2
        kp_eff = margin_share * margin / (step * float(sens[sl].max()))
        a_thrust = math.sqrt(kp_eff / 3.0)
        a = min(a_lag, a_thrust)
        factor = 2.0 if group == "orientation" else 1.0  # K_p = 2 K_p', K_i = 2 K_i'
        out.append(
            GroupProposal(
                group=group,
                pole_rad_s=a,
                limited_by="attitude lag" if a_lag <= a_thrust else "thrust margin",
                thrust_pole_rad_s=a_thrust,
                kp=factor * 3.0 * a * a,
                kd=3.0 * a,
                ki=factor * a**3,
            )
        )
    assert [p.group for p in out] == list(GROUPS)
    return out


def as_yaml(proposals: list[GroupProposal]) -> str:
    lines = []
    for key in ("kp", "kd", "ki"):
        for p in proposals:
            lines.append(f"    {key}_{p.group}: [{getattr(p, key):.4g}]")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from fpr_model.description import DescriptionError, load_description

    ap = argparse.ArgumentParser(prog="fpr_propose_gains", description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="3dsr", help="robot description (name or path)")
    ap.add_argument("--attitude-lag-s", type=float, default=0.15, help="1 / MC_ROLL_P [s]")
    ap.add_argument("--lag-ratio", type=float, default=0.375, help="a tau at most this")
    ap.add_argument("--step-m", type=float, default=0.05, help="position error step [m]")
    ap.add_argument("--step-deg", type=float, default=5.0, help="angle error step [deg]")
    ap.add_argument("--margin-share", type=float, default=0.5, help="of the hover margin")
    args = ap.parse_args(argv)
    try:
        model = FprModel(load_description(args.robot))
        props = propose(
            model,
            attitude_lag_s=args.attitude_lag_s,
            lag_ratio=args.lag_ratio,
            step_m=args.step_m,
            step_rad=math.radians(args.step_deg),
            margin_share=args.margin_share,
        )
    except (DescriptionError, OSError, ValueError) as exc:
        print(f"fpr_propose_gains: {exc}", file=sys.stderr)
        return 2
    print(
        f"# {model.description.name}: hover margin {hover_margin_n(model):.2f} N; triple poles "
        "per group (fpr_controller/gain_proposal.py)"
    )
    for p in props:
        print(
            f"#   {p.group}: a = {p.pole_rad_s:.2f} rad/s ({p.limited_by}; the thrust margin "
            f"alone allows {p.thrust_pole_rad_s:.2f})"
        )
    print(as_yaml(props))
    return 0


if __name__ == "__main__":
    sys.exit(main())
