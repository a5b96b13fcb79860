"""Thrust curve newtons <-> PX4 normalized thrust, and the shared YAML defaults."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from fpr_mavlink_bridge.thrust_curve import ThrustCurve, load_thrust_curve

YAML = Path(__file__).resolve().parents[2] / "config" / "params" / "thrust_curve.yaml"


def test_defaults_file_matches_prototype_drone():
    curve = load_thrust_curve(YAML)
    assert curve.hover_thrust_n == pytest.approx(1.05 * 9.80665, rel=1e-3)
    assert 0.5 <= curve.hover_thrust_normalized <= 0.6
    assert curve.max_thrust_n == pytest.approx(18.0, rel=2e-3)
    u, sat = curve.normalized_from_newtons(1.05 * 9.80665)
    assert u == pytest.approx(curve.hover_thrust_normalized, abs=1e-4) and not sat


@pytest.mark.parametrize("mdl_fac", [0.0, 0.1, 0.35, 1.0])
def test_round_trip_and_calibration_point(mdl_fac):
    curve = ThrustCurve(hover_thrust_n=10.0, hover_thrust_normalized=0.55, mdl_fac=mdl_fac)
    u, sat = curve.normalized_from_newtons(10.0)
    assert u == pytest.approx(0.55, abs=1e-12) and not sat
    for thrust_n in [0.0, 0.5, 3.0, 10.0, curve.max_thrust_n * 0.99]:
        u, sat = curve.normalized_from_newtons(thrust_n)
        assert 0.0 <= u <= 1.0 and not sat
        assert curve.newtons_from_normalized(u) == pytest.approx(thrust_n, abs=1e-9)
    assert curve.newtons_from_normalized(1.0) == pytest.approx(curve.max_thrust_n)


def test_mdl_fac_bends_the_curve_like_px4():
    lin = ThrustCurve(hover_thrust_n=10.0, hover_thrust_normalized=0.5, mdl_fac=0.0)
    quad = ThrustCurve(hover_thrust_n=10.0, hover_thrust_normalized=0.5, mdl_fac=0.5)
    # rel(u) = f u^2 + (1 - f) u: at u = 0.5, f = 0.5 -> 0.375, so max = 10 / 0.375.
    assert quad.max_thrust_n == pytest.approx(10.0 / 0.375)
    assert lin.max_thrust_n == pytest.approx(20.0)
    # Half the hover thrust needs more than half the hover signal on a convex curve.
    assert quad.normalized_from_newtons(5.0)[0] > 0.25
    assert lin.normalized_from_newtons(5.0)[0] == pytest.approx(0.25)


def test_clamping_and_saturation_flag():
    curve = ThrustCurve(hover_thrust_n=10.0, hover_thrust_normalized=0.5, mdl_fac=0.2)
    assert curve.normalized_from_newtons(curve.max_thrust_n * 1.5) == (1.0, True)
    assert curve.normalized_from_newtons(-1.0) == (0.0, True)
    with pytest.raises(ValueError, match="not finite"):
        curve.normalized_from_newtons(math.nan)
    assert curve.newtons_from_normalized(2.0) == pytest.approx(curve.max_thrust_n)


def test_battery_compensation_raises_signal_when_voltage_sags():
    curve = ThrustCurve(
        hover_thrust_n=10.0,
        hover_thrust_normalized=0.5,
        mdl_fac=0.1,
        battery_compensation=True,
        battery_full_voltage_v=12.6,
        battery_empty_voltage_v=10.5,
    )
    u_full = curve.normalized_from_newtons(10.0, 12.6)[0]
    u_low = curve.normalized_from_newtons(10.0, 11.34)[0]
    assert u_full == pytest.approx(0.5)
    assert u_low == pytest.approx(0.5 * 12.6 / 11.34)
    assert curve.newtons_from_normalized(u_low, 11.34) == pytest.approx(10.0)
    # unknown voltage: no compensation; below empty: clamped to the empty voltage
    assert curve.normalized_from_newtons(10.0, math.nan)[0] == pytest.approx(0.5)
    assert curve.normalized_from_newtons(10.0, 5.0)[0] == pytest.approx(0.5 * 12.6 / 10.5)
    off = ThrustCurve(hover_thrust_n=10.0, hover_thrust_normalized=0.5, mdl_fac=0.1)
    assert off.normalized_from_newtons(10.0, 11.0)[0] == pytest.approx(0.5)


@pytest.mark.parametrize(
    ("values", "name"),
    [
        ({"hover_thrust_n": -1.0, "hover_thrust_normalized": 0.5}, "hover_thrust_n"),
        ({"hover_thrust_n": 10.0, "hover_thrust_normalized": 1.2}, "hover_thrust_normalized"),
        ({"hover_thrust_n": 10.0, "hover_thrust_normalized": 0.5, "mdl_fac": 2.0}, "mdl_fac"),
        ({"hover_thrust_n": 10.0, "hover_thrust_normalized": 0.5, "mdl_fak": 0.1}, "mdl_fak"),
        ({"hover_thrust_normalized": 0.5}, "hover_thrust_n"),
        ({"hover_thrust_n": "ten", "hover_thrust_normalized": 0.5}, "hover_thrust_n"),
    ],
)
def test_bad_values_are_rejected_by_name(values, name):
    with pytest.raises(ValueError, match=name):
        ThrustCurve.from_mapping(values)


def test_bad_file_names_the_file(tmp_path):
    p = tmp_path / "tc.yaml"
    p.write_text("something_else: 1\n")
    with pytest.raises(ValueError, match="thrust_curve"):
        load_thrust_curve(p)
    with pytest.raises(ValueError, match="cannot read"):
        load_thrust_curve(tmp_path / "missing.yaml")


def test_the_relays_curve_read_names_the_parameter(tmp_path, monkeypatch):
    """One read for the relay's thrust_curve_file and fpr_calibrate_thrust's --curve: a given
    file, else fpr_config's installed one; every failure names the parameter."""
    from fpr_mavlink_bridge import relay_params
    from fpr_mavlink_bridge.relay_config import ConfigError

    assert relay_params.load_relay_thrust_curve(str(YAML)) == load_thrust_curve(YAML)
    with pytest.raises(ConfigError, match=r"^--curve = '.*absent.yaml': cannot read"):
        relay_params.load_relay_thrust_curve(str(tmp_path / "absent.yaml"), "--curve")
    monkeypatch.setattr(relay_params, "default_thrust_curve_file", lambda: YAML)
    assert relay_params.load_relay_thrust_curve("") == load_thrust_curve(YAML)
    monkeypatch.setattr(relay_params, "default_thrust_curve_file", lambda: None)
    with pytest.raises(ConfigError, match=r"^thrust_curve_file = '': .* is not installed"):
        relay_params.load_relay_thrust_curve("")
