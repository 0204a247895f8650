"""Reading YAML in bounded time and memory, with duplicate keys refused.

:func:`load_yaml` is ``yaml.safe_load`` plus four rules, each a :class:`YamlError` naming the
key and the line:

- a key given twice in one mapping is an error (``yaml.safe_load`` keeps the second silently);
  keys brought in by a merge key (``<<: *base``) may still be overridden;
- nesting deeper than :data:`MAX_DEPTH` levels is an error (the composer recurses once per
  level: deep brackets were a RecursionError);
- a document that holds more than :data:`MAX_VALUES` values once its aliases are expanded is an
  error, and so is an alias inside its own anchor: an alias bomb ("billion laughs") is a small
  graph of shared nodes whose expansion is exponential, and pydantic's error messages expand it;
- numbers with an exponent and no dot (``1e-3``, ``1e30``) are floats, as in YAML 1.2
  (``yaml.safe_load`` reads them as strings).
"""

from __future__ import annotations

import re
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

#: the most levels of nested mappings and sequences (a scenario uses about 6)
MAX_DEPTH = 64
#: the most values (keys, scalars, mappings, sequences) of a document with its aliases expanded
MAX_VALUES = 100_000
_MERGE = "tag:yaml.org,2002:merge"


class YamlError(ValueError):
    """A YAML document breaks a rule of :func:`load_yaml`: ``key`` (dotted, '' at the top),
    ``problem`` (one line, with the line number)."""

    def __init__(self, key: str, problem: str) -> None:
        self.key, self.problem = key, problem
        super().__init__(f"{key}: {problem}" if key else problem)


class _Loader(yaml.SafeLoader):
    """``SafeLoader`` whose composer stops at :data:`MAX_DEPTH` levels."""

    _depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                line = self.peek_event().start_mark.line + 1
                raise YamlError("", f"nested deeper than {MAX_DEPTH} levels at line {line}")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def load_yaml(text: str) -> Any:
    """The single document of ``text``, checked by the rules of the module docstring."""
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _Walk().check(node)
        return loader.construct_document(node)
    finally:
        loader.dispose()


class _Walk:
    """One pass over the composed node graph (each shared node once): duplicate keys, the
    expanded size and depth, recursive aliases."""

    def __init__(self) -> None:
        self.size: dict[int, tuple[int, int]] = {}  # id(node) -> (values, depth) expanded
        self.open: set[int] = set()  # nodes being walked (an alias to one of them recurses)
        self.total = 0

    def check(self, node: Node) -> None:
        values, _ = self.walk(node, "", 1)
        if values > MAX_VALUES:
            self._too_many("", node)

    def walk(self, node: Node, key: str, depth: int) -> tuple[int, int]:
        """(values, depth) of ``node`` expanded; ``key``: its dotted path, ``depth``: its level."""
        known = self.size.get(id(node))
        if known is not None:
            self._count(known, key, node, depth)
            return known
        if id(node) in self.open:
            raise YamlError(key, f"an alias refers to its own anchor at line {_line(node)}")
        if isinstance(node, ScalarNode):
            self.total += 1
            return 1, 1
        self.open.add(id(node))
        values, deepest = 1, 0
        for child, child_key in self._children(node, key):
            v, d = self.walk(child, child_key, depth + 1)
            values, deepest = values + v, max(deepest, d)
        self.open.discard(id(node))
        self.total += 1
        self.size[id(node)] = (values, deepest + 1)
        return values, deepest + 1

    def _count(self, known: tuple[int, int], key: str, node: Node, depth: int) -> None:
        """An alias: its expansion counts again, and nests where the alias stands."""
        self.total += known[0]
        if self.total > MAX_VALUES:
            self._too_many(key, node)
        if depth + known[1] - 1 > MAX_DEPTH:
            raise YamlError(
                key.split("[")[0],
                f"nested deeper than {MAX_DEPTH} levels once "
                f"the alias at line {_line(node)} is expanded",
            )

    def _too_many(self, key: str, node: Node) -> None:
        raise YamlError(
            key.split("[")[0],
            f"more than {MAX_VALUES:,} values once aliases are expanded, near line {_line(node)}",
        )

    def _children(self, node: Node, key: str) -> list[tuple[Node, str]]:
        if isinstance(node, SequenceNode):
            return [(child, f"{key}[{i}]") for i, child in enumerate(node.value)]
        assert isinstance(node, MappingNode)
        seen: dict[tuple[str, str], int] = {}
        out = []
        for k, v in node.value:
            name = k.value if isinstance(k, ScalarNode) else "?"
            path = f"{key}.{name}" if key else str(name)
            if isinstance(k, ScalarNode) and k.tag != _MERGE:
                if (k.tag, k.value) in seen:
                    raise YamlError(
                        path,
                        f"duplicate key at line {_line(k)} (first at line "
                        f"{seen[(k.tag, k.value)]})",
                    )
                seen[(k.tag, k.value)] = _line(k)
            out += [(k, path), (v, path)]
        return out


def _line(node: Node) -> int:
    return node.start_mark.line + 1
