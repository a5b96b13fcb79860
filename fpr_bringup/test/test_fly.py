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
