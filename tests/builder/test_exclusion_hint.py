"""After ``--exclude`` asks for a replacement the pool cannot give, the hint fits the case.

UR5-Fail's rule takes its whole pool (70 failures + 69 successes, the registry's counts), so an
excluded sample has no replacement in its stratum and no larger draw can give one. The hint for
a pool that is too small (``--whole-pool`` for a ``--scale mini`` tree) does not fit that: the
build says what does (keep the sample, or build without the paper's counts), and the command it
names runs.
"""

from __future__ import annotations

from failbench_hf import fixtures
from failbench_hf.builder.pipeline import read_pool
from failbench_hf.cli import main


def test_an_exclusion_in_a_stratum_drawn_whole_gets_a_hint_that_fits(tmp_path, capsys):
    root = fixtures.write(tmp_path / "src", "full", subsets=["ur5fail"], progress=False)
    pool = read_pool("ur5fail", root)
    excluded = f"ur5fail/{next(c for c in pool if c.label == 0).source_key}"
    (tmp_path / "exclude.txt").write_text(f"# reviewed: blurred\n{excluded}\n")
    argv = ["build", "--sources-root", str(root), "--out", str(tmp_path / "ds"), "--subsets",
            "ur5fail", "--exclude", str(tmp_path / "exclude.txt"), "--no-progress"]  # fmt: skip
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "replacements in stratum failure: wanted 1, pool has 0" in err
    assert (
        "these pools are too small" not in err
    )  # "a small tree builds with --whole-pool" is not this case
    assert "takes stratum failure of 'ur5fail' whole" in err
    assert f"take {excluded} out of the --exclude file" in err
    assert "Traceback" not in err
    # The other way it names: --whole-pool, the exclusion left out, no registry count check.
    assert main([*argv, "--whole-pool", "--workers", "1"]) == 0, capsys.readouterr().err
    assert "wrote 138 rows (69 failures, 69 successes)" in capsys.readouterr().out
