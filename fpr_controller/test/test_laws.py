"""The control laws behind one interface (fpr_controller.laws) and the supervisor around them."""

from __future__ import annotations

import numpy as np
import pytest

from fpr_controller.config import default_config
from fpr_controller.laws import LAWS, make_controller
from fpr_controller.laws.baseline import BaselineLaw, make_baseline_config
from fpr_controller.laws.cascade import CascadeLaw
from fpr_controller.supervisor import STATE_NAMES, Controller, Mode, State


def test_every_law_is_named_once_and_the_node_can_build_it(model, table2):
    assert list(LAWS) == ["cascade", "baseline"]
    for name in LAWS:
        ctrl = make_controller(name, model, table2, default_config(model.n_q))
        assert isinstance(ctrl, Controller) and ctrl.law.name == name
        for attr in ("name", "leads_attitude", "zero_integral", "reset", "step"):
            assert hasattr(ctrl.law, attr), (name, attr)  # ControlLaw's members
        assert len(ctrl.law.zero_integral()) == (model.n_q if name == "cascade" else 3 * model.n)


def test_an_unknown_law_is_refused_naming_the_known_ones(model, table2):
    with pytest.raises(ValueError, match="'pid' is not one of cascade, baseline"):
        make_controller("pid", model, table2, default_config(model.n_q))


def test_a_law_alone_gives_the_forces_the_supervisor_sends(model, table2):
    """The same step through the supervisor and through the law directly: the supervisor adds
    nothing to alpha_f (block 3 only turns it into thrust and attitude)."""
    ref = table2.sample(table2.start_s + 5.0)
    q, v = ref.q.copy(), ref.v.copy()
    q[0] += 0.02  # 2 cm off in x: a non-zero error
    for law in (
        CascadeLaw(model, default_config(model.n_q)),
        BaselineLaw(model, make_baseline_config()),
    ):
        ctrl = Controller(model, table2, default_config(model.n_q), law)
        assert ctrl.set_state(0.0, q, v) is None
        assert ctrl.start(0.0, at_s=-5.0)[0]  # trajectory time 5 s at now = 0
        out = ctrl.step(0.0)
        alpha_f, xi, e, ve, integral, _ = law.step(
            0.0, out.reference, ctrl._q, v, ctrl._ql, ctrl._vl, law.zero_integral(), True, None
        )
        np.testing.assert_array_equal(out.alpha_f, alpha_f)
        np.testing.assert_array_equal(out.error, e)
        assert abs(e[0] + 0.02) < 1e-12 and xi.shape == (model.n, 3)
        assert np.linalg.norm(alpha_f) > 0.0


def test_states_and_modes_are_the_message_constants():
    from fpr_msgs.msg import ControllerDiagnostics, DroneCommand

    for s in State:
        assert getattr(ControllerDiagnostics, f"STATE_{s.name}") == s
        assert STATE_NAMES[s] == s.name
    for m in Mode:
        assert getattr(DroneCommand, f"MODE_{m.name}") == m
