"""fpr_fly's output directory: a directory that already holds a flight is refused up front."""

from __future__ import annotations

from fpr_bringup.fly import fly, parse_args


def test_an_output_that_holds_a_flight_is_refused_before_anything_starts(tmp_path, capsys):
    """A second run into the same --output would have the recorder refuse to overwrite the bag
    and then the report of the earlier flight presented as this one's: fpr_fly refuses with
    exit code 2, names the directory, and starts nothing (no graph.json, no logs)."""
    for earlier in ("bag", "report"):
        out = tmp_path / earlier
        (out / earlier).mkdir(parents=True)
        code = fly(parse_args(["--output", str(out), "--timeout", "5"]))
        assert code == 2
        err = capsys.readouterr().err
        assert str(out) in err and "already holds a flight" in err and earlier in err
        assert not (out / "graph.json").exists() and not (out / "logs").exists()


def test_a_bad_robot_description_is_one_line_before_anything_starts(tmp_path, capsys):
    from fpr_model.description import config_dir

    text = (config_dir() / "robots" / "4dsr.yaml").read_text()
    bad = tmp_path / "my_robot.yaml"
    bad.write_text(text.replace("  mass_kg: 0.185\n", "  mass_kg: 0.185\n  com: [0, 0, 0.01]\n"))
    out = tmp_path / "out"
    for robot in (str(bad), str(tmp_path / "missing.yaml")):
        assert fly(parse_args(["--set", f"robot={robot}", "--output", str(out)])) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err and robot in err
        assert not out.exists()
        if robot == str(bad):
            assert "platform.com: unknown key (did you mean 'com_m'?" in err
