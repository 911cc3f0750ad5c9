"""Validated TOML: one reader for the project file and the scenario file.

:func:`read_toml` / :func:`parse_toml` give the root :class:`TomlTable`. A table hands out typed
values (``get``, ``vector``, ``windows``, ``file``), its sub-tables (``table``, ``tables`` for an
array of tables) and, at ``done()``, an error for every key nobody asked for. Every error is a
:class:`~vanpos.errors.VanposInputError` naming the file, the **line** and the dotted key
(``gnss[0].lever_arm_m``, ``segment[3].duration_s``).
"""

import math
import re
import tomllib
from pathlib import Path

from vanpos.errors import VanposInputError

_TYPE_NAMES = {float: "a number", int: "an integer", str: "a string", bool: "true or false", list: "a list",
               dict: "a table"}
_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*((?:[A-Za-z0-9_-]+|\"[^\"]*\"|'[^']*')(?:\s*\.\s*(?:[A-Za-z0-9_-]+|\"[^\"]*\"|'[^']*'))*)\s*=")


_SCHEMA = None
"""While :func:`recording_schema` runs: {(table, key): facts} of every key a reader asked for."""


class recording_schema:
    """A context in which every table records what its readers ask of each key (type, default, choices,
    bounds): running the loaders on example files inside it gives the schema the docs are generated
    from (:mod:`vanpos.docgen`). ``schema``: {(table, key): {kind, default, required, choices, minimum,
    exclusive}} with array elements' indices dropped from the table names (``gnss``, not ``gnss[1]``)."""

    def __enter__(self):
        global _SCHEMA
        self.schema, _SCHEMA = {}, {}
        return self

    def __exit__(self, *exc):
        global _SCHEMA
        self.schema, _SCHEMA = _SCHEMA, None
        return False


def _note(table, key, **facts):
    if _SCHEMA is not None:
        entry = _SCHEMA.setdefault((re.sub(r"\[\d+\]", "", table.name), key), {})
        for k, v in facts.items():
            entry.setdefault(k, v)


def _split_dotted(text):
    return [part.strip().strip("\"'") for part in re.findall(r"\"[^\"]*\"|'[^']*'|[^.]+", text)]


class _Lines:
    """Where each table and key of a TOML text starts: ``table_line[name]``, ``key_line[(name, key)]``
    with ``name`` the dotted path and array elements indexed (``camera[1].mount``)."""

    def __init__(self, text):
        self.table_line, self.key_line = {"": None}, {}
        counts = {}
        current = ""
        depth = 0  # bracket depth of a multi-line array value: its lines are not keys
        for number, raw in enumerate(text.splitlines(), start=1):
            if depth == 0:
                header = _HEADER.match(raw)
                if header:
                    is_array = header.group(1) == "[["
                    current = self._resolve(_split_dotted(header.group(2)), is_array, counts)
                    self.table_line.setdefault(current, number)
                    if is_array:  # the array as a whole starts at its first element
                        self.table_line.setdefault(current.rsplit("[", 1)[0], number)
                    continue
                key = _KEY.match(raw)
                if key:
                    parts = _split_dotted(key.group(1))
                    table = ".".join([current] + parts[:-1]) if current else ".".join(parts[:-1])
                    self.key_line.setdefault((table, parts[-1]), number)
                    for i in range(1, len(parts)):  # a dotted key also opens its tables
                        self.table_line.setdefault(".".join(filter(None, [current] + parts[:i])), number)
                    raw = raw[key.end():]
            depth = max(0, depth + _bracket_balance(raw))

    @staticmethod
    def _resolve(parts, is_array, counts):
        resolved = ""
        for i, part in enumerate(parts):
            candidate = f"{resolved}.{part}" if resolved else part
            if is_array and i == len(parts) - 1:
                counts[candidate] = counts.get(candidate, 0) + 1
            if candidate in counts:
                candidate = f"{candidate}[{counts[candidate] - 1}]"
            resolved = candidate
        return resolved


def _bracket_balance(text):
    """Open minus closed brackets of a value, outside strings and comments."""
    balance, quote = 0, None
    for ch in text:
        if quote:
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            break
        elif ch == "[":
            balance += 1
        elif ch == "]":
            balance -= 1
    return balance


class TomlTable:
    """One table being read: typed getters with their checks, sub-tables, and :meth:`done` raising on
    keys nobody asked for. ``name`` is its dotted path ('' for the file's top level)."""

    def __init__(self, data, name, path, lines):
        self.data, self.name, self.path, self.lines, self.used = data, name, path, lines, set()
        if not isinstance(data, dict):
            raise VanposInputError(f"expected a table, got {data!r}", path, self.line(), name or None)

    def key(self, name):
        """The dotted name of key ``name`` in this table."""
        return f"{self.name}.{name}" if self.name else name

    def line(self, name=None):
        """1-based line of key ``name`` (None: of the table's header), or None where unknown."""
        if name is not None and (self.name, name) in self.lines.key_line:
            return self.lines.key_line[(self.name, name)]
        if name is not None and self.key(name) in self.lines.table_line:
            return self.lines.table_line[self.key(name)]
        return self.lines.table_line.get(self.name)

    def error(self, name, message):
        """A VanposInputError about key ``name`` of this table."""
        return VanposInputError(message, self.path, self.line(name), self.key(name))

    def has(self, name):
        """True when key ``name`` is in the table."""
        return name in self.data

    def mark_used(self, *names):
        """Keys read elsewhere (by another reader of the same file): not unknown at :meth:`done`."""
        self.used.update(names)

    def get(self, name, kind, default=None, required=False, choices=None, minimum=None, exclusive=False):
        """The value of ``name`` as ``kind`` (float accepts integers); ``minimum`` (with ``exclusive``: strictly
        above it) and ``choices`` checked; ``default`` where absent unless ``required``."""
        self.used.add(name)
        _note(self, name, kind=_TYPE_NAMES[kind], default=default, required=required, choices=choices,
              minimum=minimum, exclusive=exclusive)
        if name not in self.data:
            if required:
                raise self.error(name, f"missing required key ({_TYPE_NAMES[kind]})")
            return default
        value = self.data[name]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or (kind in (int, float) and isinstance(value, bool)):
            raise self.error(name, f"expected {_TYPE_NAMES[kind]}, got {value!r}")
        if kind is float and not math.isfinite(value):
            raise self.error(name, f"expected a finite number, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(name, f"expected one of {', '.join(repr(c) for c in choices)}, got {value!r}")
        if minimum is not None and (value < minimum or (exclusive and value == minimum)):
            raise self.error(name, f"expected a value {'>' if exclusive else '>='} {minimum}, got {value!r}")
        return value

    def vector(self, name, length, default=None, required=False, nonnegative=False):
        """A list of ``length`` finite numbers as a tuple of floats."""
        _note(self, name, kind=f"a list of {length} numbers" + (" (>= 0)" if nonnegative else ""))
        value = self.get(name, list, default, required)
        if value is None:
            return None
        if len(value) != length or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                           and math.isfinite(x) for x in value):
            raise self.error(name, f"expected {length} numbers, got {value!r}")
        if nonnegative and any(x < 0 for x in value):
            raise self.error(name, f"expected non-negative numbers, got {value!r}")
        return tuple(float(x) for x in value)

    def windows(self, name):
        """A list of [start, end] pairs of finite numbers with end > start."""
        out = []
        _note(self, name, kind="a list of [start, end] pairs")
        for item in self.get(name, list, []):
            if (not isinstance(item, list) or len(item) != 2
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                               for x in item)):
                raise self.error(name, f"expected [start, end] pairs of GPS seconds of week, got {item!r}")
            if not item[1] > item[0]:
                raise self.error(name, f"a window must end after it starts, got {item!r}")
            out.append((float(item[0]), float(item[1])))
        return out

    def file(self, name, required=True):
        """A path, relative ones resolved against the folder of the file being read."""
        _note(self, name, kind="a path")
        value = self.get(name, str, None, required)
        if value is None:
            return None
        p = Path(value)
        return p if p.is_absolute() or self.path is None else (Path(self.path).parent / p)

    def table(self, name, required=False):
        """The sub-table ``name`` (an empty one where absent and not ``required``)."""
        self.used.add(name)
        _note(self, name, kind="a table", required=required)
        if name not in self.data:
            if required:
                raise self.error(name, "missing required table")
            return TomlTable({}, self.key(name), self.path, self.lines)
        return TomlTable(self.data[name], self.key(name), self.path, self.lines)

    def tables(self, name, required=False):
        """The elements of the array of tables ``[[name]]`` (a single ``[name]`` table counts as one)."""
        self.used.add(name)
        _note(self, name, kind="tables [[...]]", required=required)
        value = self.data.get(name)
        if value is None:
            if required:
                raise self.error(name, "missing required table: at least one [[" + self.key(name) + "]]")
            return []
        if isinstance(value, dict):
            return [TomlTable(value, self.key(name), self.path, self.lines)]
        if not isinstance(value, list):
            raise self.error(name, f"expected [[{self.key(name)}]] tables, got {value!r}")
        return [TomlTable(v, f"{self.key(name)}[{i}]", self.path, self.lines) for i, v in enumerate(value)]

    def done(self):
        """Raise on the first key of this table nobody asked for."""
        for key in self.used:
            _note(self, key)
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            known = ", ".join(sorted(self.used)) or "none"
            raise self.error(unknown[0], f"unknown key (misspelt, or in the wrong table?); expected one of: {known}")


def parse_toml(text, path=None) -> TomlTable:
    """The root table of TOML ``text``; ``path`` names it in errors (and anchors relative file names)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise VanposInputError(f"not valid TOML: {exc}", path) from None
    return TomlTable(data, "", path, _Lines(text))


def read_toml(path, what="file") -> TomlTable:
    """The root table of the TOML file at ``path``; a missing file, a folder, a binary file or bad TOML is
    an error naming it (``what`` says what kind of file was expected)."""
    path = Path(path)
    if path.is_dir():
        raise VanposInputError(f"expected a {what}, got a folder", path)
    if not path.is_file():
        raise VanposInputError(f"no such {what}", path)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise VanposInputError("not a text (UTF-8) file", path) from None
    return parse_toml(text, path)
