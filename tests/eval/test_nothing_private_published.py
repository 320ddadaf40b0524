"""Nothing of the machine that ran an evaluation leaves it in a submission: the staged pull
request (``push_submission --dry-run``) of a run on a private server and a local build names
the model, the backend kind and the protocol, never a URL, host, port, path or key. Header
values in ``extra_body`` are masked like every other credential, and a token given as a URL's
user name is never echoed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from backends.fake_servers import serving

from failbench_hf.cli import main
from failbench_hf.eval.backends.base import BackendError
from failbench_hf.eval.backends.registry import create_backend
from failbench_hf.eval.secrets import drop_secrets, mask_url_credentials, secret_values
from failbench_hf.subsets import SUBSETS
from tests.results.test_leaderboard import _push_module

from .conftest import make_row, write_rows

HEADER_SECRET = "Bearer hdr-5e3a9c71"
USER_TOKEN = "hf_usertoken7f2b"


@pytest.fixture(scope="module")
def local_build(tmp_path_factory) -> Path:
    """A local build with both classes of every subset (a submission covers the whole task)."""
    rows = [make_row(s, f"ep{k}", k, n_frames=8) for s in SUBSETS for k in (0, 1)]
    return write_rows(tmp_path_factory.mktemp("build") / "my_failbench", rows)


@pytest.mark.timeout(300)
def test_the_staged_pull_request_holds_no_url_host_port_path_or_key(
    local_build, tmp_path, monkeypatch, capsys
):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    run, sub, dry = tmp_path / "run", tmp_path / "sub", tmp_path / "dry"
    extra = json.dumps({"headers": {"X-Custom": HEADER_SECRET}, "top_k": 5})
    with serving("openai") as server:
        base = server.base_url
        code = main(
            ["eval", "--task", "failbench", "--detector", "openai-generic", "--dataset",
             str(local_build), "--out", str(run), "--no-progress", "--model-args",
             f"model=Qwen/Qwen3-VL-8B-Instruct,base_url={base},extra_body={extra}"]
        )  # fmt: skip
    assert code == 0
    host, port = base.split("://")[1].split("/")[0].split(":")
    config = (run / "config.json").read_text()
    assert HEADER_SECRET not in config and "hdr-5e3a9c71" not in config
    assert main(["submit", str(run), "--out", str(sub), "--model", "org/qwen-vl"]) == 0
    push = _push_module()  # upload_scripts/push_submission.py, as test_leaderboard loads it
    assert push.main([str(sub), "--dataset", str(local_build), "--allow-test-dataset",
                      "--dry-run", str(dry)]) == 0  # fmt: skip
    capsys.readouterr()
    staged = {p: p.read_text() for p in dry.rglob("*") if p.is_file()}
    assert staged
    for path, text in staged.items():
        for private in (host, f":{port}", base, str(local_build), str(tmp_path), "/v1",
                        "hdr-5e3a9c71", "Bearer", "OPENAI_API_KEY"):  # fmt: skip
            assert private not in text, f"{path.name} holds {private!r}"
    meta = yaml.safe_load(next(t for p, t in staged.items() if p.name == "metadata.yaml"))
    detector = meta["detector"]
    # What the submission does say: the model, the backend kind and the protocol.
    assert meta["model"] == "org/qwen-vl" and detector["name"] == "openai-generic"
    assert detector["backend"] == "openai"
    assert detector["config"]["model"] == "Qwen/Qwen3-VL-8B-Instruct"
    assert detector["config"]["video_input"] == "frames"
    assert detector["config"]["generation"]["max_new_tokens"] == 4096
    # A header's name says what was sent; its value is masked like every credential.
    assert detector["config"]["backend_options"]["extra_body"] == {
        "headers": {"X-Custom": "***"},
        "top_k": 5,
    }


def test_header_values_in_extra_body_are_credentials():
    body = {"headers": {"X-Custom": HEADER_SECRET, "Accept": "json"}, "top_k": 5}
    cleaned = drop_secrets({"extra_body": json.dumps(body)})
    assert HEADER_SECRET not in json.dumps(cleaned)
    assert cleaned["extra_body"]["top_k"] == 5
    assert HEADER_SECRET in secret_values({"extra_body": body})  # scrubbed from messages too


@pytest.mark.parametrize("backend", ["openai", "gemini"])
def test_a_token_as_a_url_user_name_is_never_echoed(backend, monkeypatch):
    monkeypatch.setenv("FAILBENCH_TEST_KEY", "k")
    url = f"http://{USER_TOKEN}@127.0.0.1:9/v1"
    with pytest.raises(BackendError, match="carries credentials") as err:
        create_backend(
            backend, {"model": "m", "api_key_env": "FAILBENCH_TEST_KEY", "base_url": url}
        )
    assert USER_TOKEN not in str(err.value)
    assert USER_TOKEN not in mask_url_credentials(f"POST {url}/chat failed")
