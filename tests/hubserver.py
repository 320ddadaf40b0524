"""A loopback server speaking the parts of the Hugging Face Hub HTTP API that
``huggingface_hub.snapshot_download`` uses, for tests (``HF_ENDPOINT=http://127.0.0.1:<port>``).

Endpoints, as huggingface_hub 2.x calls them (``hf_api.py``: ``dataset_info``,
``_iter_repo_tree_pages``; ``file_download.py``: ``get_hf_file_metadata``, ``http_get``):

* ``GET /api/datasets/<owner>/<name>/revision/<rev>``: ``{"id", "sha", "siblings": [...]}``;
* ``GET /api/datasets/<owner>/<name>/tree/<rev>?recursive=...``: a JSON list of
  ``{"type": "file", "path", "size", "oid"}`` (one page, no ``Link`` header);
* ``HEAD|GET /datasets/<owner>/<name>/resolve/<rev>/<path>``: the file, with ``X-Repo-Commit``,
  ``ETag`` (the git blob id) and ``Content-Length``; ``Range`` is honoured for resumed downloads.

Files named in ``Repo.lfs`` are listed as LFS files (``lfs: {oid, size}``, ETag the sha256).
``Repo.served`` and ``Repo.answer_sha`` make it lie (other bytes than it lists, a ``sha`` that is
not a commit), for the tests of what ``fetch`` verifies.

Writes, as ``HfApi.create_commit`` makes them (``_commit_api.py``: ``_fetch_upload_modes``,
``create_commit``), for model, dataset and Space repos:

* ``POST /api/<type>s/<owner>/<name>/preupload/<rev>``: every file ``uploadMode: regular``;
* ``POST /api/<type>s/<owner>/<name>/commit/<rev>[?create_pr=1]``: the ndjson payload
  (``header``, base64 ``file``, ``deletedFile``) applied on top of ``rev``; with ``create_pr``
  the commit goes to a new ``refs/pr/<n>`` (recorded in ``Repo.pulls``) and the answer carries
  the PR's ``.../discussions/<n>`` URL, as the real Hub's does. LFS uploads are not spoken.

Unknown repos and revisions answer 404 with the ``X-Error-Code`` the real Hub sends
(``RepoNotFound`` / ``RevisionNotFound`` / ``EntryNotFound``). Every request is logged in
``requests`` (and its ``Authorization`` header in ``authorizations``) so a test can see which
revision was asked for and which token was sent.
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, unquote, urlsplit

_PREFIX = {"model": "", "dataset": "datasets/", "space": "spaces/"}


def git_blob_id(data: bytes) -> str:
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


@dataclass
class PullRequest:
    """One PR opened by ``create_commit(create_pr=True)``: its title, description, the
    commit on ``refs/pr/<num>`` and that commit's files."""

    num: int
    title: str
    description: str
    sha: str
    files: dict[str, bytes]


@dataclass
class Repo:
    commits: dict[str, dict[str, bytes]] = field(default_factory=dict)  # sha -> path -> bytes
    refs: dict[str, str] = field(default_factory=dict)  # branch -> sha
    # Files stored in LFS: the tree lists ``lfs: {oid: sha256, size}`` and the file's ETag is the
    # sha256, as on the real Hub.
    lfs: set[str] = field(default_factory=set)
    # A lying Hub, for tests: bytes served for a path instead of the committed ones (the listing
    # still describes the committed file), and a ``sha`` answered for every revision.
    served: dict[str, bytes] = field(default_factory=dict)
    answer_sha: str | None = None
    # Pull requests opened through the commit endpoint, in order (number = index + 1).
    pulls: list[PullRequest] = field(default_factory=list)

    def commit(self, files: dict[str, bytes], branch: str = "main", sha: str = "") -> str:
        """Add a commit holding ``files`` and point ``branch`` at it; returns its sha."""
        listing = json.dumps(sorted((p, git_blob_id(b)) for p, b in files.items()))
        sha = sha or hashlib.sha1(listing.encode()).hexdigest()
        self.commits[sha] = dict(files)
        self.refs[branch] = sha
        return sha

    def commit_tree(self, folder: Path, branch: str = "main", sha: str = "") -> str:
        files = {
            p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*"))
            if p.is_file()
        }
        return self.commit(files, branch, sha)


class FakeHub:
    """``with FakeHub() as hub: hub.repo("owner/name").commit_tree(folder)``; ``hub.endpoint``."""

    def __init__(self) -> None:
        self.repos: dict[str, Repo] = {}  # datasets, by owner/name
        self.other_repos: dict[tuple[str, str], Repo] = {}  # (model | space, owner/name)
        self.requests: list[tuple[str, str]] = []
        self.authorizations: list[str | None] = []
        hub = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:  # quiet
                pass

            def do_GET(self) -> None:
                hub._handle(self, body=True)

            def do_HEAD(self) -> None:
                hub._handle(self, body=False)

            def do_POST(self) -> None:
                hub._handle_post(self)

        self._server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.endpoint = f"http://127.0.0.1:{self._server.server_address[1]}"
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)

    def repo(self, repo_id: str, repo_type: str = "dataset") -> Repo:
        if repo_type == "dataset":
            return self.repos.setdefault(repo_id, Repo())
        return self.other_repos.setdefault((repo_type, repo_id), Repo())

    def _find(self, repo_type: str, repo_id: str) -> Repo | None:
        if repo_type == "dataset":
            return self.repos.get(repo_id)
        return self.other_repos.get((repo_type, repo_id))

    def __enter__(self) -> FakeHub:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._server.shutdown()
        self._server.server_close()

    # --- request handling -------------------------------------------------------------------

    def _send(self, h, status: int, data: bytes = b"", headers: dict | None = None, body=True):
        h.send_response(status)
        for k, v in (headers or {}).items():
            h.send_header(k, v)
        h.send_header("Content-Length", str(len(data)))
        h.end_headers()
        if body:
            h.wfile.write(data)

    def _error(self, h, code: str, body: bool) -> None:
        msg = json.dumps({"error": code}).encode()
        self._send(h, 404, msg, {"X-Error-Code": code, "Content-Type": "application/json"}, body)

    def _files(self, h, repo_id: str, rev: str, body: bool) -> tuple[str, dict] | None:
        """(commit, files) of ``repo_id`` at ``rev``; None once a 404 has been sent."""
        repo = self.repos.get(repo_id)
        if repo is None:
            self._error(h, "RepoNotFound", body)
            return None
        sha = repo.refs.get(rev, rev if rev in repo.commits else None)
        if sha is None:
            self._error(h, "RevisionNotFound", body)
            return None
        return sha, repo.commits[sha]

    @staticmethod
    def _tree_entry(repo: Repo, path: str, data: bytes) -> dict:
        entry = {"type": "file", "path": path, "size": len(data), "oid": git_blob_id(data)}
        if path in repo.lfs:
            pointer = f"oid sha256:{hashlib.sha256(data).hexdigest()}\nsize {len(data)}\n"
            entry["oid"] = git_blob_id(pointer.encode())
            entry["lfs"] = {
                "oid": hashlib.sha256(data).hexdigest(),
                "size": len(data),
                "pointerSize": len(pointer),
            }
        return entry

    def _handle(self, h, body: bool) -> None:
        url = urlsplit(h.path)
        path = unquote(url.path)
        self.requests.append((h.command, path))
        self.authorizations.append(h.headers.get("Authorization"))
        m = re.fullmatch(r"/api/datasets/([^/]+/[^/]+)/(revision|tree)/([^/]+)", path)
        if m:
            repo_id, kind, rev = m.groups()
            if (found := self._files(h, repo_id, rev, body)) is None:
                return
            sha, files = found
            if kind == "revision":
                info = {
                    "id": repo_id,
                    "sha": self.repos[repo_id].answer_sha or sha,
                    "private": False,
                    "siblings": [{"rfilename": p} for p in sorted(files)],
                }
            else:
                info = [
                    self._tree_entry(self.repos[repo_id], p, b) for p, b in sorted(files.items())
                ]
            data = json.dumps(info).encode()
            return self._send(h, 200, data, {"Content-Type": "application/json"}, body)
        m = re.fullmatch(r"/datasets/([^/]+/[^/]+)/resolve/([^/]+)/(.+)", path)
        if m:
            repo_id, rev, file = m.groups()
            if (found := self._files(h, repo_id, rev, body)) is None:
                return
            sha, files = found
            if file not in files:
                return self._error(h, "EntryNotFound", body)
            repo = self.repos[repo_id]
            data = repo.served.get(file, files[file])
            etag = hashlib.sha256(data).hexdigest() if file in repo.lfs else git_blob_id(data)
            headers = {"X-Repo-Commit": sha, "ETag": f'"{etag}"'}
            rng = re.fullmatch(r"bytes=(\d+)-", h.headers.get("Range", ""))
            if rng and body:
                start = int(rng.group(1))
                headers["Content-Range"] = f"bytes {start}-{len(data) - 1}/{len(data)}"
                return self._send(h, 206, data[start:], headers, body)
            return self._send(h, 200, data, headers, body)
        self._send(h, 404, b"not found", {"X-Error-Code": "EntryNotFound"}, body)

    # --- writes: preupload and commit ---------------------------------------------------------

    def _handle_post(self, h) -> None:
        url = urlsplit(h.path)
        path = unquote(url.path)
        self.requests.append((h.command, path))
        self.authorizations.append(h.headers.get("Authorization"))
        data = h.rfile.read(int(h.headers.get("Content-Length") or 0))
        m = re.fullmatch(r"/api/(model|dataset|space)s/([^/]+/[^/]+)/(preupload|commit)/(.+)", path)
        if not m:
            return self._send(h, 404, b"not found", {"X-Error-Code": "EntryNotFound"})
        repo_type, repo_id, kind, rev = m.groups()
        repo = self._find(repo_type, repo_id)
        if repo is None:
            return self._error(h, "RepoNotFound", True)
        parent = repo.refs.get(rev, rev if rev in repo.commits else None)
        if parent is None:
            return self._error(h, "RevisionNotFound", True)
        if kind == "preupload":
            files = json.loads(data)["files"]
            answer = {
                "files": [
                    {"path": f["path"], "uploadMode": "regular", "shouldIgnore": False}
                    for f in files
                ]
            }
            body = json.dumps(answer).encode()
            return self._send(h, 200, body, {"Content-Type": "application/json"})
        files = dict(repo.commits[parent])
        header: dict = {}
        for line in data.splitlines():
            item = json.loads(line)
            value = item["value"]
            if item["key"] == "header":
                header = value
            elif item["key"] == "file":
                files[value["path"]] = base64.b64decode(value["content"])
            elif item["key"] == "deletedFile":
                files.pop(value["path"], None)
            else:  # lfsFile, deletedFolder, copies: not spoken here
                msg = json.dumps({"error": f"unsupported commit operation {item['key']}"})
                return self._send(h, 400, msg.encode(), {"Content-Type": "application/json"})
        create_pr = parse_qs(url.query).get("create_pr") == ["1"]
        web = f"{self.endpoint}/{_PREFIX[repo_type]}{repo_id}"
        if create_pr:
            num = len(repo.pulls) + 1
            sha = hashlib.sha1(f"{repo_type} {repo_id} pr {num} {parent}".encode()).hexdigest()
            repo.commit(files, branch=f"refs/pr/{num}", sha=sha)
            title, description = header.get("summary", ""), header.get("description", "")
            repo.pulls.append(PullRequest(num, title, description, sha, files))
            pr_url = f"{web}/discussions/{num}"
        else:
            sha, pr_url = repo.commit(files, branch=rev), None
        answer = {"commitUrl": f"{web}/commit/{sha}", "commitOid": sha, "pullRequestUrl": pr_url}
        self._send(h, 200, json.dumps(answer).encode(), {"Content-Type": "application/json"})
