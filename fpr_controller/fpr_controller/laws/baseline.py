"""Baseline law (issue 8): what a user without this project would do. No rclpy.

Each drone is flown by a standard cascaded position controller (PX4-like PID on position) to its
inverse-geometric-model target: the reference configuration q_d(t) of the trajectory is turned
into per-drone references once, with fpr_model, and from then on every drone knows only its own
mass — not the legs, not the platform, not the other drones:

  xi_i,d      = f_i(q_d)                       (eq. 2-3, FprModel tip positions)
  xi_i,d_dot  = J_i(q_d) v_d                   (eq. 8)
  xi_i,d_ddot = J_i(q_d) dv_d + Jdot_i v_d     (derivative of eq. 8)
  f_i = m_i (xi_i,d_ddot + K_p e_p + K_d e_v + K_i int(e_p)) - m_i g     (world, N)

with e_p = xi_i,d - xi_i and e_v = xi_i,d_dot - xi_i_dot, the drone's position and velocity from
the estimated configuration (f_i(q) and J(q) v_q). Then exactly the cascade's block 3 (eq. 31-34,
:func:`fpr_controller.blocks.block3` in the supervisor, fpr_controller.supervisor), the
same thrust limits, anti-windup policy and safety state machine (stale/NaN/HOLD/DESCEND), but
without the cascade's attitude lead (attitude_lead_s is ignored): a standard position controller
sends the force direction as it is. In the flight graph its state comes from the estimator in
constant-velocity mode (`implies` in config/graph/flight.yaml), so no part of the loop uses the
FPR dynamic model.

Gains: per world axis, the values of a standard position controller for a ~1 kg quadrotor,
K_p 6 [1/s^2], K_d 4.5 [1/s], K_i 0.5 [1/s^3]: for a free drone of the assumed mass, per axis
s^3 + 4.5 s^2 + 6 s + 0.5, poles -2.21 +- 0.86j and -0.089 (the slow integrator pole is the usual
PX4-like choice: the integral only trims steady offsets). The integral is clamped to
+-4 m s per axis: K_i * 4 = 2 m/s^2, enough for a 1 kg drone's integrator to take up the ~2 N
share of the legs and platform it does not know about (a 0.3 m s clamp as the cascade's would
leave it ~0.3 m low for ever). Like PX4, it is also frozen while the thrust saturates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fpr_controller.blocks import error_floats
from fpr_controller.config import (
    ConfigurationError,
    ControllerConfig,
    Gains,
    make_gains,
    setting_vector,
)
from fpr_controller.supervisor import Controller
from fpr_model.model import FprModel
from fpr_model.trajectory import Trajectory, TrajectorySample


@dataclass
class BaselineConfig:
    """Per-axis (world x, y, z) position-controller gains and the integral clamp [m s]."""

    gains: Gains
    integral_limit: np.ndarray

    def validate(self) -> None:
        for name in ("kp", "kd", "ki"):
            if getattr(self.gains, name).shape != (3,):
                raise ConfigurationError(f"baseline {name}: expected 3 values (x, y, z)")
        self.integral_limit = setting_vector("baseline_integral_limit", self.integral_limit, 3)
        if np.any(self.integral_limit < 0.0):
            raise ConfigurationError("baseline_integral_limit: must be >= 0")


def make_baseline_config(kp=6.0, kd=4.5, ki=0.5, integral_limit=4.0) -> BaselineConfig:
    """Validated baseline settings; scalars are broadcast to the three axes. The gain checks are
    the cascade's (K_p, K_d > 0, 0 <= K_i < K_p K_d); errors name `baseline_<gain>[axis]`."""
    try:
        gains = make_gains(3, kp, kd, ki)
    except ConfigurationError as exc:
        raise ConfigurationError(f"baseline_{exc}") from exc
    cfg = BaselineConfig(gains, np.asarray(integral_limit, dtype=float))
    cfg.validate()
    return cfg


class BaselineLaw:
    """Per-drone position control to f_i(q_d(t)) (fpr_controller.laws.ControlLaw). `e_q` and
    `v_d - v` in its result stay those of the passive architecture (eq. 27), so both laws are
    reported alike; its integral is the drones' position integral (3n, m s) and its cond(J) is
    NaN (this law never inverts J)."""

    name = "baseline"
    leads_attitude = False  # PX4's position controller sends the force direction as it is

    def __init__(self, model: FprModel, baseline: BaselineConfig | None = None):
        self.model = model
        self.n = model.n
        self.baseline = make_baseline_config() if baseline is None else baseline
        self.baseline.validate()
        self._mass_l = model.drone_masses_kg.astype(float).tolist()
        self._gravity_l = model.gravity.astype(float).tolist()
        g = self.baseline.gains
        self._axis_gains = (
            g.kp.tolist(),
            g.kd.tolist(),
            g.ki.tolist(),
            self.baseline.integral_limit.tolist(),
        )

    def reset(self) -> None:
        pass  # nothing cached between steps

    def zero_integral(self) -> list[float]:
        return [0.0] * (3 * self.model.n)

    def drone_references(self, ref: TrajectorySample) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-drone position [m], velocity [m/s], acceleration [m/s^2] references (3n each,
        world) of the configuration reference: f_i(q_d), J v_d, J dv_d + Jdot v_d."""
        evd = self.model.evaluate(ref.q, ref.v)
        return evd.xi.reshape(-1), evd.xi_dot, evd.J @ ref.dv + evd.jdot_v

    def step(self, dt, ref, q, v, ql, vl, integral, integrate, wb):  # types: ControlLaw.step
        """f_i of the module docstring (ControlLaw.step); `wb` is not used (this law knows
        no model to estimate b with)."""
        xd, vd, ad = (a.tolist() for a in self.drone_references(ref))
        ev = self.model.evaluate(q, v)  # the drones' own positions f_i(q) and velocities J v
        x, xdot = ev.xi.reshape(-1).tolist(), ev.xi_dot.tolist()
        kp, kd, ki, lim = self._axis_gains
        new_integral, f = [], []
        for k in range(3 * self.n):
            i, ax = divmod(k, 3)
            ep, ev_ = xd[k] - x[k], vd[k] - xdot[k]
            s = integral[k]
            if integrate:  # conditional integration (anti-windup)
                s = max(min(s + ep * dt, lim[ax]), -lim[ax])
            new_integral.append(s)
            acc = ad[k] + kp[ax] * ep + kd[ax] * ev_ + ki[ax] * s
            f.append(self._mass_l[i] * (acc - self._gravity_l[ax]))  # m_i (...) - m_i g
        e = error_floats(ref.q.tolist(), ql)
        ve = [a - b for a, b in zip(ref.v.tolist(), vl, strict=True)]
        return np.array(f), ev.xi, e, ve, new_integral, math.nan


class BaselineController(Controller):
    """The supervisor around the baseline law: everything but the law is the cascade
    controller's (commands, block 3, limits, state machine, diagnostics fields)."""

    def __init__(
        self,
        model: FprModel,
        trajectory: Trajectory,
        config: ControllerConfig,
        baseline: BaselineConfig | None = None,
    ):
        law = BaselineLaw(model, baseline)
        self.baseline = law.baseline
        super().__init__(model, trajectory, config, law)

    def drone_references(self, ref: TrajectorySample) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The law's per-drone references (BaselineLaw.drone_references)."""
        return self.law.drone_references(ref)
