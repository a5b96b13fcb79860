"""The paper's cascade law (section 4, Fig. 3 blocks 1-2, and section 5.3). No rclpy.

Block 1, outer loop: error e_q (eq. 27, orientation part from eq. 25, fpr_controller.blocks) and
the PID law
    alpha_dv = dv_d + K_d (v_d - v) + K_p e_q + K_i int(e_q)          (eq. 28 + section 5.3)
Block 2: alpha_f = J^-T (M alpha_dv + c) (eq. 29), or the pseudo-inverse form (eq. 30) when
3n > n_q, as :meth:`fpr_model.model.FprModel.inverse_dynamics` computes them (tested equal), with
M alpha_dv + c from one RNEA pass (:func:`fpr_model.control_terms.control_terms`).
Block 3 (eq. 31-34) is the supervisor's, shared by every law.

Anti-windup: the integral state is clamped per coordinate to +-integral_limit, and not
accumulated when the supervisor says so (after a saturated step).
Disturbance compensation (beyond the paper): the model-based estimator's disturbance
acceleration b (dv_q = M^-1 (J^T f - c) + b) is cancelled by alpha_dv - W b in block 2 (W b as
the supervisor clamps it; W = 0: off, the paper's law).
"""

from __future__ import annotations

import math

import eigenpy  # Eigen's decompositions, as Pinocchio ships them
import numpy as np

from fpr_controller.blocks import error_floats
from fpr_controller.config import ControllerConfig
from fpr_controller.supervisor import Controller
from fpr_model.control_terms import control_terms
from fpr_model.model import FprModel, SingularConfigurationError
from fpr_model.trajectory import Trajectory


class CascadeLaw:
    """Blocks 1-2 of the paper's cascade (fpr_controller.laws.ControlLaw)."""

    name = "cascade"
    leads_attitude = True  # this project's attitude lead (ControllerConfig.attitude_lead_s)

    def __init__(self, model: FprModel, config: ControllerConfig):
        self.model = model
        self.config = config
        self._square = 3 * model.n == model.n_q
        self._gains_key: tuple | None = None
        self.reset()

    def reset(self) -> None:
        self._cond_exact = math.nan
        self._steps_since_cond = 0

    def zero_integral(self) -> list[float]:
        return [0.0] * self.model.n_q

    def _gain_lists(self) -> tuple[list[float], list[float], list[float], list[float]]:
        """K_p, K_d, K_i and the integral limit as float lists, rebuilt if the config changes."""
        g, lim = self.config.gains, self.config.integral_limit
        key = self._gains_key
        if key is None or key[0] is not g or key[1] is not lim:
            self._gains_key = (g, lim)  # the objects themselves: identity, not equality
            self._gains_l = (
                g.kp.tolist(),
                g.kd.tolist(),
                g.ki.tolist(),
                np.asarray(lim, dtype=float).tolist(),
            )
        return self._gains_l

    def _solve_forces(self, J: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, float]:
        """alpha_f = J^-T tau (eq. 29) or the eq. 30 form, behind the singular-J guard. Returns
        alpha_f and the exact 2-norm cond(J) when it was computed this step (else NaN).

        Square J: one LU inverse X = J^-1 (Eigen's PartialPivLU through eigenpy, ~2 us where
        np.linalg.inv costs ~6 us in wrapper overhead on a 9 x 9), and the Frobenius bound
        cond_2(J) <= ||J||_F ||X||_F <= n_q cond_2(J). When the bound is <= max_cond, J is
        certainly acceptable and no SVD is needed (a few us instead of ~14 us). Otherwise the
        exact SVD check decides (raises SingularConfigurationError above max_cond), so the guard
        triggers exactly where the SVD check did. An exactly singular J (LU failure) or a
        non-finite bound (Eigen's LU does not fail on a singular J: it returns Inf/NaN) goes to
        the SVD check too: no NaN or absurd force is ever returned."""
        cfg = self.config
        if not self._square:  # eq. 30: the SVD check every step (not the 3-DSR's case)
            cnd = self.model.check_jacobian(J, cfg.max_cond)
            return J @ np.linalg.solve(J.T @ J, tau), cnd.cond
        X = eigenpy.PartialPivLU(J).inverse()
        jf, xf = J.ravel(), X.ravel()
        bound = math.sqrt(float(jf @ jf) * float(xf @ xf))  # NaN/Inf when J is singular
        cond = math.nan
        if not bound <= cfg.max_cond or self._steps_since_cond <= 0:
            cnd = self.model.check_jacobian(J, cfg.max_cond)  # raises when singular
            cond = cnd.cond
            self._steps_since_cond = cfg.cond_refresh_steps
        self._steps_since_cond -= 1
        alpha_f = X.T @ tau
        if not math.isfinite(float(alpha_f @ alpha_f)):  # NaN/Inf anywhere (or > 1e154 N)
            raise SingularConfigurationError(
                "J^-T (M alpha_dv + c) is not finite", cond=math.inf, sigma_min=0.0
            )
        return alpha_f, cond

    def step(self, dt, ref, q, v, ql, vl, integral, integrate, wb):  # types: ControlLaw.step
        """Blocks 1-2 (ControlLaw.step). Commits nothing but the cond(J) cache: on
        SingularConfigurationError the step is not taken."""
        kp, kd, ki, lim = self._gain_lists()
        # eq. 27-28 on plain floats (n_q values; a dozen tiny array operations cost more)
        e = error_floats(ref.q.tolist(), ql)
        ve = [a - b for a, b in zip(ref.v.tolist(), vl, strict=True)]
        if integrate:  # conditional integration (anti-windup), clamped
            integral = [
                max(min(i + x * dt, m), -m) for i, x, m in zip(integral, e, lim, strict=True)
            ]
        a = [  # eq. 28 + I
            d + gd * w + gp * x + gi * y
            for d, gd, w, gp, x, gi, y in zip(
                ref.dv.tolist(), kd, ve, kp, e, ki, integral, strict=True
            )
        ]
        if wb is not None:  # the estimated disturbance cancelled (module docstring)
            a = [x - y for x, y in zip(a, wb, strict=True)]
        # M alpha_dv + c, J and xi in one RNEA pass (fpr_model.control_terms: half the cost
        # of evaluate() + M a + c, equal to it), then eq. 29/30 behind the J check, as
        # FprModel.inverse_dynamics (equality is tested)
        ct = control_terms(self.model, q, v, np.array(a))
        alpha_f, cond = self._solve_forces(ct.J, ct.tau)
        if math.isnan(cond):
            cond = self._cond_exact
        self._cond_exact = cond
        return alpha_f, ct.xi, e, ve, integral, cond


class CascadeController(Controller):
    """The supervisor around the cascade law: the paper's controller of one robot."""

    def __init__(self, model: FprModel, trajectory: Trajectory, config: ControllerConfig):
        super().__init__(model, trajectory, config, CascadeLaw(model, config))
