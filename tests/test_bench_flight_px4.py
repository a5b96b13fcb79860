"""bench_flight's px4_sitl mode: each PX4 SITL run gets its emulated twin in the same benchmark
run, and the comparison table checks the issue's two targets per coordinate."""

from __future__ import annotations

import importlib.util
import sys

from tests.helpers.procs import REPO_ROOT


def _bench():
    path = REPO_ROOT / "benchmarks" / "bench_flight.py"
    spec = importlib.util.spec_from_file_location("bench_flight_under_test", path)
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(path.parent))
    spec.loader.exec_module(mod)
    return mod


def test_px4_sitl_runs_fly_their_emulated_twin_first():
    b = _bench()
    assert b.with_emulated_twins(["cascade:paper:px4_sitl"]) == [
        "cascade:paper",
        "cascade:paper:px4_sitl",
    ]
    assert b.with_emulated_twins(["cascade:paper:central+px4_sitl", "cascade:ideal"]) == [
        "cascade:paper:central",
        "cascade:paper:central+px4_sitl",
        "cascade:ideal",
    ]
    # listed already (before or after): not flown twice
    assert b.with_emulated_twins(["cascade:paper", "cascade:paper:px4_sitl"]) == [
        "cascade:paper",
        "cascade:paper:px4_sitl",
    ]
    assert b.with_emulated_twins(["cascade:paper:px4_sitl", "cascade:paper"]) == [
        "cascade:paper:px4_sitl",
        "cascade:paper",
    ]


def test_the_comparison_table_checks_both_targets():
    b = _bench()

    def run(mode, x, roll):
        rows = {
            "x": {"mean_abs_error": x, "paper_mean_abs_error": 0.021},
            "roll": {"mean_abs_error": roll, "paper_mean_abs_error": 7.25},
        }
        return {"controller": "cascade", "profile": "paper", "mode": mode, "table3": rows}

    emu, px4 = run("lockstep", 0.005, 0.7), run("px4_sitl", 0.009, 0.8)
    md = "\n".join(b.px4_comparison([emu, px4]))
    assert "cascade / paper / px4_sitl vs cascade / paper" in md
    assert "| x | 0.005 | 0.009 | 1.80 | 0.0105 | **no** |" in md  # 1.8 x the emulated
    assert "| roll | 0.7 | 0.8 | 1.14 | 3.625 | yes |" in md
    assert b.px4_comparison([px4]) == []  # no twin: no table
