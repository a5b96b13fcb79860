"""Gains proposed from a description (fpr_controller.gain_proposal)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from fpr_controller import gain_proposal
from fpr_controller.gain_proposal import hover_margin_n, propose
from fpr_model.description import load_description, parse_description
from fpr_model.model import FprModel


def test_the_3dsr_gets_the_poles_its_tuning_started_from():
    # docs/controller.md "Gain tuning": every loop (s + 2.5)^3 before the Table 2 search
    props = {p.group: p for p in propose(FprModel(load_description("3dsr")))}
    for g, kp, ki in (
        ("position", 18.75, 15.625),
        ("orientation", 37.5, 31.25),
        ("joints", 18.75, 15.625),
    ):
        p = props[g]
        assert (p.kp, p.kd, p.ki) == pytest.approx((kp, 7.5, ki))
        assert p.limited_by == "attitude lag"
        # the error loop's poles: K_p' = K_p / 2 for the orientation (eq. 25: half the rotation)
        f = 2.0 if g == "orientation" else 1.0
        roots = np.roots([1.0, p.kd, p.kp / f, p.ki / f])
        np.testing.assert_allclose(roots.real, -2.5, atol=1e-3)


def test_a_robot_short_of_thrust_gets_slower_poles_within_its_margin():
    raw = copy.deepcopy(load_description("4dsr").raw)
    raw["defaults"]["leg"]["drone"]["max_thrust_n"] = 13.5
    model = FprModel(parse_description(raw))
    share = 0.5
    props = {p.group: p for p in propose(model, margin_share=share)}
    assert all(p.limited_by == "thrust margin" and p.pole_rad_s < 2.5 for p in props.values())
    # check on the model: the position step's K_p' step in x asks at most share x the margin
    q0 = model.nominal_configuration()
    ev = model.evaluate(q0, np.zeros(model.n_q))
    hover = np.linalg.norm(
        model.inverse_dynamics(ev, np.zeros(model.n_q)).reshape(model.n, 3), axis=1
    )
    worst = 0.0
    for k in range(3):
        dv = np.zeros(model.n_q)
        dv[k] = props["position"].kp * 0.05
        f = np.linalg.norm(model.inverse_dynamics(ev, dv).reshape(model.n, 3), axis=1)
        worst = max(worst, float(np.max(f - hover)))
    assert 0.5 * share * hover_margin_n(model) < worst <= share * hover_margin_n(model) + 1e-9


def test_cli_prints_controller_yaml_lines_and_one_line_errors(capsys):
    assert gain_proposal.main(["--robot", "6dus"]) == 0
    out = capsys.readouterr().out
    assert "    kp_joints: [18.75]" in out and "attitude lag" in out
    assert gain_proposal.main(["--robot", "6dus", "--step-m", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "step_m must be finite and > 0" in err
    assert math.isfinite(hover_margin_n(FprModel(load_description("6dus"))))
