"""The exit rule over the upload scripts: the same as ``failbench``'s (test_exit_rule.py).

Each script in ``upload_scripts/`` parses its arguments and runs its work through
``failbench_hf.cli.run_by_the_rule``, so ``cli.exit_code`` decides its status: 2 for a command
line that is wrong (an unknown flag; a ``--repo`` that is no repo id, a ``--source`` that is no
public URL: both typed by the user), 1 for an input that cannot be used, a folder refused or a
push the Hub did not take. A script added without rows here fails
:func:`test_every_script_has_its_cases`; one that returns a status of its own fails
:func:`test_no_script_decides_its_own_status`.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hubserver import FakeHub
from minirun import make_run
from rowfactory import small_benchmark

from failbench_hf import cli

REPO = Path(__file__).resolve().parents[2]
SCRIPTS = REPO / "upload_scripts"
SOURCE = "https://huggingface.co/datasets/org/results/discussions/1"

# Each script with an input that does not exist (MISSING) or is a file where a folder is
# wanted (FILE): a failure (1) naming it.
MISSING_INPUT = {
    "push_dataset": ["MISSING", "--dry-run", "--repo", "me/scratch"],
    "push_metric": ["--stage-only", "FILE"],
    "push_submission": ["MISSING", "--dry-run", "OUT"],
    "push_model_results": ["MISSING", "--source", SOURCE, "--dry-run", "OUT"],
}
# Each script with a value typed wrong on its command line: usage (2), said naming the option.
BAD_VALUE = {
    "push_dataset": (["MISSING", "--dry-run", "--repo", "no-slash"], "--repo"),
    "push_metric": (["--stage-only", "OUT", "--repo", "a/b/c"], "--repo"),
    "push_submission": (["MISSING", "--dry-run", "OUT", "--repo", "a/ b"], "--repo"),
    "push_model_results": (["MISSING", "--source", "ftp://huggingface.co/x"], "--source"),
}


def _script_names() -> set[str]:
    return {p.stem for p in SCRIPTS.glob("*.py")}


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _argv(argv: list[str], tmp_path: Path) -> list[str]:
    (tmp_path / "FILE").write_text("a file where a folder is wanted\n")
    names = ("MISSING", "OUT", "FILE")
    return [str(tmp_path / a) if a in names else a for a in argv]


def test_every_script_has_its_cases():
    assert _script_names() == set(MISSING_INPUT) == set(BAD_VALUE)


def test_no_script_decides_its_own_status():
    """``main`` returns what ``run_by_the_rule`` gives, and nothing in a script returns or exits
    with a number but 0: a failure is raised, and the rule says what it is."""
    for name in sorted(_script_names()):
        tree = ast.parse((SCRIPTS / f"{name}.py").read_text())
        main = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "main")
        returns = [n for n in ast.walk(main) if isinstance(n, ast.Return)]
        assert len(returns) == 1 and isinstance(returns[0].value, ast.Call), name
        assert ast.unparse(returns[0].value.func) == "run_by_the_rule", name
        for node in ast.walk(tree):
            value = node.value if isinstance(node, ast.Return) else None
            if isinstance(node, ast.Call) and ast.unparse(node.func) == "sys.exit":
                value = node.args[0] if node.args else None
            if isinstance(value, ast.Constant):
                assert value.value == 0, f"{name}.py:{node.lineno}: {ast.unparse(node)}"


@pytest.mark.parametrize("name", sorted(MISSING_INPUT))
def test_an_unknown_flag_is_a_usage_error(name, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        _load(name).main([*_argv(MISSING_INPUT[name], tmp_path), "--no-such-flag"])
    assert stop.value.code == 2
    assert "unrecognized arguments: --no-such-flag" in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(BAD_VALUE))
def test_a_value_typed_wrong_is_a_usage_error_naming_the_option(name, tmp_path, capsys):
    argv, option = BAD_VALUE[name]
    code = _load(name).main(_argv(argv, tmp_path))
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f"{name}: {option}") and "Traceback" not in err, err
    assert not (tmp_path / "OUT").exists()  # checked before anything is read or written


@pytest.mark.parametrize("name", sorted(MISSING_INPUT))
def test_a_missing_input_is_a_failure_naming_it(name, tmp_path, capsys):
    code = _load(name).main(_argv(MISSING_INPUT[name], tmp_path))
    err = capsys.readouterr().err
    assert code == 1, err
    assert err.startswith(f"{name}: ") and "Traceback" not in err, err
    assert str(tmp_path / "MISSING") in err or str(tmp_path / "FILE") in err, err


@pytest.fixture(scope="module")
def submission(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("scripts")
    out = root / "sub"
    run = make_run(root / "run", "random")
    assert cli.main(["submit", str(run), "--out", str(out), "--model", "org/model"]) == 0
    return out


def test_a_refused_dry_run_folder_is_a_failure(submission, tmp_path, capsys):
    """A dry run into a file: the folder is refused (never written), a failure."""
    (tmp_path / "FILE").write_text("mine\n")
    argv = [str(submission), "--allow-test-dataset", "--dry-run", str(tmp_path / "FILE")]
    code = _load("push_submission").main(argv)
    err = capsys.readouterr().err
    assert code == 1 and "is not a folder; refusing to replace it" in err, err
    assert (tmp_path / "FILE").read_text() == "mine\n"


def test_a_push_the_hub_refuses_is_a_failure(submission, tmp_path):
    """The loopback Hub has no such repo (404 over real HTTP): 1, one line, the token unsaid."""
    token = "hf_loopbackSECRETtoken0123456789"
    with FakeHub() as hub:
        env = {**os.environ, "PYTHONPATH": str(REPO), "HF_ENDPOINT": hub.endpoint,
               "HF_HUB_OFFLINE": "0", "HF_TOKEN": token}  # fmt: skip
        proc = subprocess.run(
            [sys.executable, str(SCRIPTS / "push_submission.py"), str(submission),
             "--allow-test-dataset", "--repo", "org/nowhere"],
            capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path,
        )  # fmt: skip
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert proc.stderr.startswith("push_submission: pull request on datasets/org/nowhere failed")
    assert "Traceback" not in proc.stderr and token not in proc.stderr + proc.stdout


def test_a_dropped_connection_is_a_failure_too(tmp_path, monkeypatch, capsys):
    """huggingface_hub raises its HTTP errors as OSError but a refused connection as its HTTP
    client's own error: a failed push all the same (1), not a traceback."""
    import huggingface_hub
    from huggingface_hub.errors import HfHubHTTPError

    from failbench_hf.builder.emit import write_dataset

    client = sys.modules[HfHubHTTPError.__mro__[1].__module__.split(".")[0]]
    assert not issubclass(client.ConnectError, OSError)  # what the rule alone would not map

    def refused(self, *args, **kwargs):
        raise client.ConnectError("[Errno 111] Connection refused")

    monkeypatch.setattr(huggingface_hub.HfApi, "create_repo", refused)
    write_dataset(small_benchmark(1), tmp_path / "ds")
    code = _load("push_dataset").main([str(tmp_path / "ds"), "--repo", "me/scratch"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert (
        err
        == "push_dataset: upload to datasets/me/scratch failed: [Errno 111] Connection refused\n"
    )


def test_the_rule_names_the_scripts_errors():
    from failbench_hf.atomic import FolderRefused
    from failbench_hf.hub import PublishError, RepoIdError
    from failbench_hf.results.leaderboard.submission import SubmissionError

    assert cli.exit_code(RepoIdError("x")) == 2
    for failure in (PublishError("x"), FolderRefused("x"), SubmissionError("x")):
        assert cli.exit_code(failure) == 1, failure
