"""The baseline detectors' options as ``--model-args`` gives them (strings): a bad value is a
one-line error naming the option, never a ValueError or OverflowError traceback."""

from __future__ import annotations

import pytest

from failbench_hf.cli import main
from failbench_hf.eval.backends.base import BackendError
from failbench_hf.eval.backends.baseline import BaselineBackend

BAD = [
    ("seed", "abc"),
    ("seed", ""),
    ("seed", "1e400"),
    ("seed", "1.5"),
    ("seed", True),
    ("p_success", "abc"),
    ("p_success", "nan"),
    ("p_success", "2"),
    ("delay_s", "abc"),
    ("delay_s", "inf"),
    ("delay_s", "-1"),
    ("batch_size", "abc"),
    ("batch_size", "1e9"),
    ("batch_size", "0"),
]


@pytest.mark.parametrize(("option", "value"), BAD)
def test_a_bad_option_value_is_a_backend_error_naming_it(option, value):
    with pytest.raises(BackendError, match=rf"baseline: {option} "):
        BaselineBackend(mode="random", **{option: value})


def test_strings_that_are_numbers_are_taken():
    b = BaselineBackend(mode="random", seed="7", p_success="0.25", delay_s="0", batch_size="3")
    assert (b.seed, b.p_success, b.delay_s, b.batch_size) == (7, 0.25, 0.0, 3)


def test_seed_abc_on_the_random_baseline_is_a_one_line_error(tmp_path, capsys):
    """Before: ``ValueError: invalid literal for int() with base 10: 'abc'`` and a traceback."""
    code = main(
        ["eval", "--task", "failbench_mini", "--detector", "random", "--model-args", "seed=abc"]
        + ["--dataset", "mini", "--out", str(tmp_path / "run"), "--limit", "2", "--no-progress"]
    )
    err = capsys.readouterr().err
    assert code != 0
    assert "baseline: seed 'abc' must be an integer" in err
    assert "Traceback" not in err
