"""The control laws, siblings behind one interface (`ControlLaw`). No rclpy.

A law maps the estimated state and the reference sample to the drones' forces alpha_f (3n,
world, N); the supervisor (fpr_controller.supervisor) does the rest: trajectory clock, input
checks, block 3 (eq. 31-34), safety states. `LAWS` names each law for the node's `law`
parameter; `make_controller` builds the supervisor around one.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from fpr_controller.config import ControllerConfig
from fpr_controller.laws.baseline import BaselineController, BaselineLaw
from fpr_controller.laws.cascade import CascadeController, CascadeLaw
from fpr_controller.supervisor import Controller
from fpr_model.model import FprModel
from fpr_model.trajectory import Trajectory, TrajectorySample


class ControlLaw(Protocol):
    """What the supervisor asks of a law."""

    #: the law's name (the node's `law` parameter, the diagnostics)
    name: str
    #: whether block 3 leads the force direction (ControllerConfig.attitude_lead_s)
    leads_attitude: bool

    def zero_integral(self) -> list[float]:
        """The integral state at start."""

    def reset(self) -> None:
        """Forget what the law cached between steps (back to IDLE)."""

    def step(
        self,
        dt: float,
        ref: TrajectorySample,
        q: np.ndarray,
        v: np.ndarray,
        ql: list[float],
        vl: list[float],
        integral: list[float],
        integrate: bool,
        wb: list[float] | None,
    ) -> tuple[np.ndarray, np.ndarray, list[float], list[float], list[float], float]:
        """One step over dt [s] from the valid state (q, v_q; also as float lists ql, vl):
        (alpha_f (3n, world, N), drone positions xi (n, 3), e_q, v_d - v, new integral state,
        cond(J) or NaN). `integrate` is False after a saturated step (anti-windup); `wb` is the
        clamped disturbance W b to cancel, or None. Commits nothing the supervisor owns: on
        SingularConfigurationError the step is not taken."""


#: the laws by name; the first is the default
LAWS: dict[str, type[Controller]] = {
    "cascade": CascadeController,
    "baseline": BaselineController,
}


def make_controller(
    law: str, model: FprModel, trajectory: Trajectory, config: ControllerConfig, **options
) -> Controller:
    """The supervisor around the law named `law`; `options` are that law's own settings
    (the baseline's `baseline=BaselineConfig`)."""
    try:
        cls = LAWS[law]
    except KeyError:
        raise ValueError(f"law {law!r} is not one of {', '.join(LAWS)}") from None
    return cls(model, trajectory, config, **options)


__all__ = [
    "LAWS",
    "BaselineController",
    "BaselineLaw",
    "CascadeController",
    "CascadeLaw",
    "ControlLaw",
    "make_controller",
]
