"""fpr_common.keys: an unknown key is refused naming the file, its path and the closest key."""

import pytest


def test_unknown_key_names_file_path_and_closest():
    from fpr_common.keys import UnknownKeyError, check_keys

    check_keys({"a": 1}, {"a", "b"})
    with pytest.raises(UnknownKeyError) as e:
        check_keys({"step_timout_s": 240}, {"step_timeout_s", "robot"}, "variables", "g.yaml")
    assert str(e.value) == (
        "g.yaml: variables.step_timout_s: unknown key (did you mean 'step_timeout_s'?)"
    )
    with pytest.raises(UnknownKeyError, match=r"x: unknown key \(valid keys: a, b\)"):
        check_keys({"x": 1}, ["b", "a"])
