"""Shared scaffolding of the source-adapter tests in tests/sources/.

Every adapter test module writes its source's fixture tree, reads the candidate pool through
``failbench_hf.sources.read``, checks the views against the registry's layouts, runs the
subset's sampling rule against the registry counts, and checks error messages on broken trees.
Those steps are the same for all 14 sources, so they live here once; each test module keeps only
what is specific to its source (its label mapping, filters, file layout and error wording).

Fixture factories return pytest fixtures; a module binds them to the names its tests use, e.g.::

    full_root = tree_fixture(NAME, "full")
    full_pool = pool_fixture(NAME)
    mini_tree = tree_fixture(NAME, "mini")
    mini_root = copy_fixture(NAME, "mini_tree")

Pytest registers a fixture under the module attribute it is bound to, so the test signatures
(``def test_x(full_pool, mini_root)``) stay as they were. Trees are written once per module;
a test that edits a tree takes a ``copy_fixture`` copy, which costs a file copy instead of a
second fixture write (the fixture writers are byte-deterministic, see
``assert_fixture_deterministic``, so a copy is the same tree as a fresh write).
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
from collections import Counter
from collections.abc import Callable, Hashable, Iterable, Sequence
from pathlib import Path
from typing import Any

import av
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from failbench_hf import fixtures, sources
from failbench_hf.builder.rules import rule_for
from failbench_hf.builder.sampling import SamplingRule, ShortfallError, apply_rule
from failbench_hf.media import read_index_pattern
from failbench_hf.sources import Candidate, SourceFormatError
from failbench_hf.subsets import SUBSETS

# --- fixture factories -----------------------------------------------------------------------


def tree_fixture(name: str, scale: str) -> Any:
    """A module-scoped fixture: a sources root holding ``name``'s fixture tree at ``scale``.

    The tree is shared by every test of the module, so tests must not edit it; take a
    ``copy_fixture`` copy for that.
    """

    @pytest.fixture(scope="module")
    def _tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
        root = tmp_path_factory.mktemp(f"{name}_{scale}")
        fixtures.write(root, scale, [name], progress=False)
        return root

    return _tree


def pool_fixture(name: str, root: str = "full_root") -> Any:
    """A module-scoped fixture: the candidate pool read from the tree of fixture ``root``.

    The list is shared by the module's tests: filter or extend copies of it, never edit it.
    """

    @pytest.fixture(scope="module")
    def _pool(request: pytest.FixtureRequest) -> list[Candidate]:
        return read_pool(name, request.getfixturevalue(root))

    return _pool


def copy_fixture(name: str, root: str = "mini_root") -> Any:
    """A function-scoped fixture: a fresh sources root (the test's ``tmp_path``) holding a copy
    of ``name``'s tree from the module-scoped fixture ``root``, free for the test to edit."""

    @pytest.fixture
    def _copy(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
        shutil.copytree(request.getfixturevalue(root) / name, tmp_path / name)
        return tmp_path

    return _copy


# --- reading and error checks ----------------------------------------------------------------


def read_pool(name: str, root: Path) -> list[Candidate]:
    """All candidates of source ``name`` under the sources root ``root``."""
    return list(sources.read(name, root))


def read_fails(name: str, root: Path, match: str | None = None) -> SourceFormatError:
    """Assert that reading ``name`` from ``root`` raises SourceFormatError (matching the regex
    ``match`` when given); return the error for further checks on its message."""
    with pytest.raises(SourceFormatError, match=match) as err:
        list(sources.read(name, root))
    return err.value


def empty_source(name: str, root: Path) -> Path:
    """Create an empty ``root/<name>`` folder, assert that reading it fails as empty, and return
    the folder so the caller can add stray entries and check the next message."""
    folder = root / name
    folder.mkdir(parents=True)
    read_fails(name, root, "is empty")
    return folder


def views_of(c: Candidate) -> list[tuple[str, str, str]]:
    """The (name, role, media) triples of a candidate's views, as the registry lists layouts."""
    return [(v.name, v.role, v.media) for v in c.views]


def assert_views_match_registry(name: str, pool: Iterable[Candidate]) -> None:
    """Every candidate's views form one of the layouts the registry lists for subset ``name``."""
    spec = SUBSETS[name]
    for c in pool:
        assert spec.accepts_layout(views_of(c)), (c.source_key, views_of(c), spec.layouts)


def assert_instruction_clean(pool: Iterable[Candidate], words: Iterable[str]) -> None:
    """No instruction contains any of ``words`` (compared lower-case): the label must not leak
    into the prompt."""
    words = [w.lower() for w in words]
    for c in pool:
        low = c.instruction.lower()
        leaked = [w for w in words if w in low]
        assert not leaked, (c.source_key, c.instruction, leaked)


# --- sampling rule ---------------------------------------------------------------------------


def keys(selection: Iterable[Candidate]) -> list[str]:
    """Source keys of a selection, in its order (apply_rule sorts by source key)."""
    return [c.source_key for c in selection]


def select_registry_counts(
    name: str, pool: Sequence[Candidate], seed: int = 0
) -> tuple[SamplingRule, list[Candidate]]:
    """Run subset ``name``'s rule on ``pool`` and assert the selection has the registry's size,
    failure count and success count; return the rule and the selection."""
    spec = SUBSETS[name]
    rule = rule_for(name)
    sel = apply_rule(rule, pool, seed)
    got = (len(sel), sum(c.label == 0 for c in sel), sum(c.label == 1 for c in sel))
    assert got == (spec.n, spec.n_failure, spec.n_success)
    return rule, sel


def assert_seeded(
    rule: SamplingRule,
    pool: Sequence[Candidate],
    sel: Sequence[Candidate],
    seed: int,
    other_seed: int,
    *,
    other_differs: bool = True,
) -> None:
    """``sel`` (the rule's selection at ``seed``) comes back at the same seed, and
    ``other_seed`` gives a different selection - or, with ``other_differs=False`` (a rule that
    takes the whole pool), the same one."""
    assert keys(apply_rule(rule, pool, seed)) == keys(sel)
    other = keys(apply_rule(rule, pool, other_seed))
    if other_differs:
        assert set(other) != set(keys(sel)), f"seeds {seed} and {other_seed} gave one selection"
    else:
        assert other == keys(sel)


def assert_exclusion_replaced(
    rule: SamplingRule,
    pool: Sequence[Candidate],
    sel: Sequence[Candidate],
    victim: Candidate,
    seed: int = 0,
    *,
    exclude: str | None = None,
    also_by: Iterable[Callable[[Candidate], Hashable]] = (),
) -> list[Candidate]:
    """Excluding ``victim`` (by ``exclude``, its sample id by default) from ``sel`` removes it,
    brings in exactly one replacement, and keeps the count of every stratum (and of every key
    in ``also_by``); return the new selection."""
    redo = apply_rule(rule, pool, seed, exclude=[exclude or victim.sample_id])
    assert victim.source_key not in set(keys(redo))
    assert len(set(keys(redo)) - set(keys(sel))) == 1
    for key in (rule.stratum, *also_by):
        assert Counter(key(c) for c in redo) == Counter(key(c) for c in sel)
    return redo


def assert_shortfall(
    name: str,
    pool: Sequence[Candidate],
    *fragments: str,
    seed: int = 0,
    exclude: Iterable[str] = (),
) -> ShortfallError:
    """Subset ``name``'s rule cannot meet ``pool``: assert ShortfallError whose message holds
    each of ``fragments`` literally; return the error."""
    with pytest.raises(ShortfallError) as err:
        apply_rule(rule_for(name), pool, seed, exclude=exclude)
    msg = str(err.value)
    for fragment in fragments:
        assert fragment in msg, (fragment, msg)
    return err.value


# --- fixture trees and file edits ------------------------------------------------------------


def tree_digest(folder: Path) -> dict[str, str]:
    """SHA-256 of every file below ``folder``, keyed by its relative path."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def assert_fixture_deterministic(name: str, tmp_path: Path, scale: str = "mini") -> None:
    """Two writes of ``name``'s fixture tree with the same seed are byte-identical."""
    fixtures.write(tmp_path / "a", scale, [name], progress=False)
    fixtures.write(tmp_path / "b", scale, [name], progress=False)
    a, b = tree_digest(tmp_path / "a" / name), tree_digest(tmp_path / "b" / name)
    assert a, f"the {name} fixture wrote no files"
    assert a == b


def read_jsonl(path: Path) -> list[dict]:
    """The JSON objects of a JSON-lines file, skipping blank lines."""
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def write_jsonl(path: Path, rows: Iterable[dict]) -> None:
    """Write ``rows`` as a JSON-lines file, one object a line."""
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


# The two Guardian sources (bdv2fail, ur5fail) share one metadata file format and one reader.


def guardian_metadata(root: Path, name: str) -> Path:
    """The execution metadata file of Guardian source ``name`` under the sources root."""
    return root / name / "metadata_execution.jsonl"


def guardian_rows(root: Path, name: str) -> list[dict]:
    """The rows of a Guardian source's execution metadata, in file order."""
    return read_jsonl(guardian_metadata(root, name))


def write_guardian_rows(root: Path, name: str, rows: Iterable[dict]) -> None:
    """Replace a Guardian source's execution metadata with ``rows``."""
    write_jsonl(guardian_metadata(root, name), rows)


def guardian_row_of(root: Path, name: str, c: Candidate) -> dict:
    """The metadata row a Guardian candidate was read from (``attributes["line"]``, 1-based)."""
    return guardian_rows(root, name)[c.attributes["line"] - 1]


def edit_parquet(
    path: Path, edit: Callable[[list[dict]], list[dict]], *, keep_schema: bool = True
) -> None:
    """Rewrite the parquet table at ``path`` with its rows passed through ``edit``; the column
    types stay those of the file unless ``keep_schema`` is false."""
    table = pq.read_table(path)
    rows = edit(table.to_pylist())
    schema = table.schema if keep_schema else None
    pq.write_table(pa.Table.from_pylist(rows, schema=schema), path)


def frame_indices(data: bytes) -> list[int]:
    """The index pattern (failbench_hf.media) of every frame of an encoded video, in order: the
    fixtures stamp each frame with its source index, so this shows which frames a cut kept."""
    with av.open(io.BytesIO(data)) as c:
        return [read_index_pattern(f.to_ndarray(format="rgb24")) for f in c.decode(video=0)]
