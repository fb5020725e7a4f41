"""The one reader of every YAML file viscal reads (models, configurations, cameras,
parameter selections): plain data with the line of every key and item, or a typed error.

PyYAML's ``safe_load`` is safe against code execution but not against input a new user
(or a broken editor) can produce: it raises bare UnicodeDecodeError, RecursionError,
ValueError or ConstructorError, lets duplicate keys silently win last, builds unhashable
complex keys, turns a 400-digit integer into a value that overflows every float
conversion downstream, and an alias bomb (a few hundred bytes of nested ``*a`` references)
expands to millions of nodes when walked. :func:`read_yaml` closes each of these:

* the bytes must be UTF-8 (a BOM is dropped) and at most :data:`MAX_BYTES`;
* nesting is limited to :data:`MAX_DEPTH` levels, aliases to :data:`MAX_ALIASES` uses, and
  the document walked with its aliases expanded to :data:`MAX_EXPANSION` more nodes than
  it has (so the alias bomb is refused in milliseconds, not expanded);
* only the core tags are accepted: ``!!str``, ``!!int``, ``!!float``, ``!!bool``,
  ``!!null``, ``!!seq``, ``!!map`` (``!!timestamp`` values are kept as their text, and
  OpenCV's ``!!opencv-matrix`` is read as the mapping it is);
  ``!!python/...``, ``!!binary``, ``!!set``, merge keys ``<<`` and local ``!tags`` are
  refused with the file and line; an explicit tag whose text is not of its type
  (``!!float abc``) is refused;
* integers must fit in 64 bits, and a float literal that overflows a double (``1.0e999``)
  is refused; ``.inf`` and ``.nan`` written as such are kept for the reader's own
  finiteness checks;
* scalars resolve as PyYAML writes them (YAML 1.1): ``1e-3`` without a dot is text, which
  keeps a name such as ``1e5`` that viscal's writer leaves unquoted a name; readers that
  want a number say so (:func:`number_hint`);
* mapping keys must be scalars and unique; they are read as their text (``1: x`` has the
  key ``"1"``).

Every refusal is the caller's error type (``ModelError``, ``DataError``, ``VisionError``,
...) with the file and the 1-based line.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

from viscal.errors import ViscalError

MAX_BYTES = 64 * 2 ** 20  # a configuration list of 100,000 poses is ~20 MB
MAX_DEPTH = 64            # viscal's own files nest at most 5 levels
MAX_ALIASES = 1000
MAX_EXPANSION = 10_000    # nodes that aliases may add to the document when expanded
MAX_INT = 2 ** 63 - 1

_CORE = "tag:yaml.org,2002:"
_FLOAT12 = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+\Z")
_INF_NAN = re.compile(r"[-+]?\.(?:inf|Inf|INF|nan|NaN|NAN)\Z")


def number_hint(value) -> str:
    """`` (write 1.0e-3: YAML reads 1e-3 as text)`` for text that reads as a float in
    YAML 1.2 but not 1.1, else ""."""
    if isinstance(value, str) and _FLOAT12.match(value.strip()):
        mant, _, exp = value.strip().lower().partition("e")
        fixed = (mant if "." in mant else mant + ".0") + "e" + (exp if exp[:1] in "+-" else "+" + exp)
        return f" (write {fixed}: YAML reads {value.strip()} as text)"
    return ""


def _tag_text(tag: str) -> str:
    return "!!" + tag[len(_CORE):] if tag.startswith(_CORE) else tag


def _loader_class():
    """A safe loader whose composer enforces the depth and alias budgets (built lazily:
    importing yaml costs start-up time for commands that read no YAML)."""
    import yaml
    from yaml.composer import Composer
    from yaml.constructor import SafeConstructor
    from yaml.resolver import Resolver

    try:  # libyaml's parser (9x faster) under Python's composer, which counts the budgets
        from yaml._yaml import CParser as Parser
    except ImportError:
        from yaml.parser import Parser
        from yaml.reader import Reader
        from yaml.scanner import Scanner

        class Parser(Reader, Scanner, Parser):  # noqa: F811 - the pure-Python stack
            def __init__(self, stream):
                Reader.__init__(self, stream)
                Scanner.__init__(self)
                yaml.parser.Parser.__init__(self)

    class Loader(Composer, Parser, SafeConstructor, Resolver):
        def __init__(self, stream):
            Parser.__init__(self, stream)
            Composer.__init__(self)
            SafeConstructor.__init__(self)
            Resolver.__init__(self)
            self.viscal_depth = 0
            self.viscal_aliases = 0
            self.viscal_nodes = 0

        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent):
                self.viscal_aliases += 1
                if self.viscal_aliases > MAX_ALIASES:
                    raise yaml.MarkedYAMLError(
                        problem=f"more than {MAX_ALIASES} aliases (*name)",
                        problem_mark=self.peek_event().start_mark)
                return super().compose_node(parent, index)
            self.viscal_depth += 1
            self.viscal_nodes += 1
            if self.viscal_depth > MAX_DEPTH:
                raise yaml.MarkedYAMLError(problem=f"nested deeper than {MAX_DEPTH} levels",
                                           problem_mark=self.peek_event().start_mark)
            try:
                return super().compose_node(parent, index)
            finally:
                self.viscal_depth -= 1

    return Loader


class YamlDoc:
    """Plain data of a YAML file and the line of every mapping key and sequence item.

    ``where`` tuples address a value: ``("chains", "arm", 3, "d")``."""

    def __init__(self, path: str, error: type[ViscalError]):
        self.path = path
        self.error_type = error
        self.lines: dict[tuple, int] = {}
        self.data: Any = None

    def line(self, where: tuple) -> int | None:
        """The line of ``where`` or of its nearest located parent."""
        w: tuple | None = tuple(where)
        while w is not None:
            if w in self.lines:
                return self.lines[w]
            w = w[:-1] if w else None
        return None

    def error(self, where: tuple, message: str) -> ViscalError:
        """The caller's error for ``where``: file, line and dotted field name."""
        field = ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in where)
        return self.error_type(message, path=self.path, line=self.line(where),
                               column=field.replace(".[", "[") or None)


def parse_yaml(text: str, path: str, error: type[ViscalError] = ViscalError) -> YamlDoc:
    """Parse ``text`` (the contents of ``path``) under the rules of the module doc;
    ``doc.data`` is None for an empty document."""
    import yaml

    doc = YamlDoc(path, error)
    loader = None
    try:
        loader = _loader_class()(text)
        node = loader.get_single_node()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        line = mark.line + 1 if mark is not None else None
        if isinstance(exc, yaml.reader.ReaderError) and isinstance(exc.character, int):
            problem = f"character #x{exc.character:04x} is not allowed in YAML text"
            line = text[:exc.position].count("\n") + 1
        raise error(f"not valid YAML: {problem}", path=path, line=line) from None
    except RecursionError:  # cannot happen below MAX_DEPTH; kept as a last guard
        raise error(f"not valid YAML: nested too deeply", path=path) from None
    finally:
        if loader is not None:
            loader.dispose()
    if node is None:
        return doc
    size = _expanded_size(doc, node, {}, 0, yaml)
    if size > loader.viscal_nodes + MAX_EXPANSION:
        raise error(f"aliases expand the document to {size:,} nodes from "
                    f"{loader.viscal_nodes:,} (more than {MAX_EXPANSION:,} extra: an alias "
                    "bomb?)", path=path, line=node.start_mark.line + 1)
    doc.data = _build(doc, node, ())
    return doc


def _expanded_size(doc: YamlDoc, node, memo: dict, depth: int, yaml) -> int:
    """Nodes of the document with every alias expanded, counted on the node graph (each
    node once), so a bomb is measured without being expanded."""
    key = id(node)
    if key in memo:
        if memo[key] is None:
            raise doc.error_type("an anchor contains an alias of itself (a recursive "
                                 "structure)", path=doc.path, line=node.start_mark.line + 1)
        return memo[key]
    if depth > 2 * MAX_DEPTH:
        raise doc.error_type(f"nested deeper than {2 * MAX_DEPTH} levels through aliases",
                             path=doc.path, line=node.start_mark.line + 1)
    memo[key] = None
    if isinstance(node, yaml.MappingNode):
        children = [n for pair in node.value for n in pair]
    elif isinstance(node, yaml.SequenceNode):
        children = node.value
    else:
        children = []
    memo[key] = 1 + sum(_expanded_size(doc, c, memo, depth + 1, yaml) for c in children)
    return memo[key]


def read_yaml(path: str | Path, error: type[ViscalError] = ViscalError,
              what: str = "YAML file") -> YamlDoc:
    """Read and parse the YAML file ``path`` (``what`` names it in messages)."""
    from viscal.fileio import read_input

    path = str(path)
    data = read_input(path, error, what, MAX_BYTES + 1)
    if len(data) > MAX_BYTES:
        raise error(f"{what} is larger than {MAX_BYTES // 2 ** 20} MB", path=path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{what} is not UTF-8 text (byte 0x{data[exc.start]:02x})", path=path,
                    line=data[:exc.start].count(b"\n") + 1) from None
    return parse_yaml(text, path, error)


def _build(doc: YamlDoc, node, where: tuple):
    """Plain data of ``node`` (sizes and depth already checked by _expanded_size)."""
    import yaml

    line = node.start_mark.line + 1
    doc.lines.setdefault(where, line)
    if isinstance(node, yaml.MappingNode):
        if node.tag not in (_CORE + "map", _CORE + "opencv-matrix"):
            raise doc.error_type(f"tag {_tag_text(node.tag)} is not allowed", path=doc.path,
                                 line=line)
        out: dict[str, Any] = {}
        for k, v in node.value:
            kline = k.start_mark.line + 1
            if not isinstance(k, yaml.ScalarNode):
                raise doc.error_type("a mapping key must be a plain name, not a list or "
                                     "mapping", path=doc.path, line=kline)
            if k.tag == _CORE + "merge":
                raise doc.error_type("merge keys (<<) are not supported", path=doc.path,
                                     line=kline)
            _scalar(doc, k, kline)  # refuses bad tags on keys too
            key = k.value
            if key in out:
                raise doc.error_type(f"duplicate key {key!r} (first at line "
                                     f"{doc.lines.get(where + (key,))})", path=doc.path,
                                     line=kline)
            doc.lines[where + (key,)] = kline
            out[key] = _build(doc, v, where + (key,))
        return out
    if isinstance(node, yaml.SequenceNode):
        if node.tag != _CORE + "seq":
            raise doc.error_type(f"tag {_tag_text(node.tag)} is not allowed", path=doc.path,
                                 line=line)
        return [_build(doc, v, where + (i,))
                for i, v in enumerate(node.value)]
    return _scalar(doc, node, line)


def _scalar(doc: YamlDoc, node, line: int):
    tag, text = node.tag, node.value
    kind = tag[len(_CORE):] if tag.startswith(_CORE) else None

    def bad(what: str) -> ViscalError:
        shown = text if len(text) <= 40 else text[:37] + "..."
        return doc.error_type(f"{shown!r} is not {what}", path=doc.path, line=line)

    if kind == "str":
        return text
    if kind == "null":
        return None
    if kind == "bool":
        value = {"yes": True, "no": False, "true": True, "false": False, "on": True,
                 "off": False}.get(text.lower())
        if value is None:
            raise bad("a boolean")
        return value
    if kind == "int":
        from yaml.constructor import SafeConstructor
        digits = text.replace("_", "")
        if len(digits) > 40:
            raise doc.error_type(f"integer of {len(digits)} digits is out of range",
                                 path=doc.path, line=line)
        try:
            value = SafeConstructor.construct_yaml_int(SafeConstructor(), node)
        except (ValueError, TypeError, IndexError):
            raise bad("an integer") from None
        if abs(value) > MAX_INT:
            raise doc.error_type(f"integer {text} is out of range (more than 64 bits)",
                                 path=doc.path, line=line)
        return value
    if kind == "float":
        return _float(doc, text, text.replace("_", ""), line)
    if kind == "timestamp":
        return text
    raise doc.error_type(f"tag {_tag_text(tag)} is not allowed (only plain YAML: text, "
                         "numbers, booleans, null, lists, mappings)", path=doc.path, line=line)


def _float(doc: YamlDoc, text: str, clean: str, line: int) -> float:
    if _INF_NAN.match(clean):
        sign = -1.0 if clean.startswith("-") else 1.0
        return math.nan if "nan" in clean.lower() else sign * math.inf
    if ":" in clean:  # YAML 1.1 sexagesimal, 1:30.5
        try:
            sign = -1.0 if clean.startswith("-") else 1.0
            value = 0.0
            for part in clean.lstrip("+-").split(":"):
                value = value * 60 + float(part)
            value *= sign
        except ValueError:
            value = None
    else:
        try:
            value = float(clean)
        except ValueError:
            value = None
    if value is None:
        shown = text if len(text) <= 40 else text[:37] + "..."
        raise doc.error_type(f"{shown!r} is not a number", path=doc.path, line=line)
    if not math.isfinite(value):
        raise doc.error_type(f"number {text[:40]} is out of range (beyond 1.8e308)",
                             path=doc.path, line=line)
    return value
