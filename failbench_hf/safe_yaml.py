"""YAML loading that cannot be made to hang: aliases may not expand past a bound.

``yaml.safe_load`` already refuses Python tags, but an anchor referenced by aliases that are
themselves anchored ("billion laughs") builds a document of a few hundred bytes whose *expanded*
size is exponential. The loader itself stays fast (the aliases share one object), but anything
that walks the result as a tree (dropping secrets, ``json.dumps`` into ``config.json``, a deep
copy without memo) never finishes; a 607-byte bomb under a task's ``metadata:`` hung
``failbench eval``. So the node graph is measured before it is constructed: every value counted
as often as aliases repeat it, and a document past :data:`MAX_EXPANDED_NODES` (or one that
refers to itself) is refused with the reason.

Also the one wording of "this text file is not UTF-8" (:func:`not_utf8_message`), shared by every
text input the package reads (YAMLs, the build manifest, exclusion files), low enough in the
package that ``eval/`` and ``builder/`` both use it without importing each other.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

#: Values (scalars, sequences and mappings, keys included) a document may expand to. A task or
#: detector YAML holds a few hundred; this leaves room for anything hand-written.
MAX_EXPANDED_NODES = 100_000


class YamlLoadError(ValueError):
    """A YAML document that is malformed, recursive or expands past the bound."""


def expanded_size(root: yaml.Node, limit: int = MAX_EXPANDED_NODES) -> int:
    """How many values ``root`` holds with every alias expanded, counted iteratively (deep
    nesting is no recursion) with one visit per distinct node (so the count is linear in the
    document, whatever it expands to). Stops counting past ``limit``."""
    size: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if children_done:
            on_path.discard(key)
            total = 1 + sum(size[id(c)] for c in _children(node))
            size[key] = min(total, limit + 1)
            continue
        if key in size:
            continue
        if key in on_path:
            raise YamlLoadError("an alias refers to a value that contains it (a recursive alias)")
        on_path.add(key)
        stack.append((node, True))
        for child in _children(node):
            if id(child) in on_path:
                raise YamlLoadError(
                    "an alias refers to a value that contains it (a recursive alias)"
                )
            if id(child) not in size:
                stack.append((child, False))
    return size[id(root)]


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def safe_load_bounded(text: str, limit: int = MAX_EXPANDED_NODES) -> Any:
    """``yaml.safe_load(text)``, refusing documents whose aliases expand past ``limit`` values.

    Raises :class:`yaml.YAMLError` for syntax errors (with its mark, as ``safe_load`` does) and
    :class:`YamlLoadError` for a bomb, a recursive alias or nesting too deep to read.
    """
    loader = yaml.SafeLoader(text)
    try:
        try:
            node = loader.get_single_node()
        except RecursionError:
            raise YamlLoadError("nested too deeply to read") from None
        if node is None:
            return None
        n = expanded_size(node, limit)
        if n > limit:
            raise YamlLoadError(
                f"its aliases expand to more than {limit:,} values (an alias bomb?);"
                " write the values out, or anchor fewer of them"
            )
        try:
            return loader.construct_document(node)
        except RecursionError:
            raise YamlLoadError("nested too deeply to read") from None
    finally:
        loader.dispose()


def not_utf8_message(path: Path, data: bytes, exc: UnicodeDecodeError, what: str) -> str:
    """``PATH:LINE: WHAT is not UTF-8 text (byte .. at offset ..)``: the one wording for every
    text input file the package reads (manifest, exclusion file, task and detector YAMLs)."""
    line = data.count(b"\n", 0, exc.start) + 1
    return (
        f"{path}:{line}: {what} is not UTF-8 text (byte {data[exc.start]:#04x} at offset "
        f"{exc.start}); save it as UTF-8"
    )
