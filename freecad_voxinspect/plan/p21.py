"""A small ISO 10303-21 (STEP physical file) reader: entity instances by id, lazily parsed.

OpenCASCADE's XCAF GD&T reader drops a few semantic details (the sign of a lower deviation,
limits-and-fits classes, faces given through ``ITEM_IDENTIFIED_REPRESENTATION_USAGE``); ``ap242``
reads those from the file text with this module. Only what PMI needs: no schema, no validation.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from freecad_voxinspect.common.errors import InputError

_ENTITY = re.compile(rb"#(\d+)\s*=\s*(([A-Za-z_0-9]*)(?:[^;']+|'[^']*')*);")
_COMMENT = re.compile(rb"/\*.*?\*/", re.S)
_REF = re.compile(rb"#(\d+)")
_STRING = re.compile(rb"'[^']*'")
_BAD_CHAR = re.compile(rb"[^A-Za-z0-9_#$*().,+\-\s\"!';]")  # characters STEP allows outside strings
MAX_DEPTH = 100  # parameter lists nested deeper than this are refused (real files stay below 10)
_TOKEN = re.compile(r"""\s*(?:
    (?P<ref>\#\d+)
  | (?P<str>'(?:[^']|'')*')
  | (?P<enum>\.[A-Z_0-9]+\.)
  | (?P<num>[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?))
  | (?P<kw>[A-Za-z_][A-Za-z_0-9]*)
  | (?P<open>\()
  | (?P<close>\))
  | (?P<comma>,)
  | (?P<null>[$*])
  | (?P<bin>"[0-9A-F]*")
)""", re.X)


@dataclass(frozen=True)
class Ref:
    """A reference ``#id`` to another entity instance."""

    id: int


@dataclass(frozen=True)
class Typed:
    """A typed parameter such as ``LENGTH_MEASURE(0.2)``."""

    type: str
    args: tuple


class P21File:
    """The DATA section of a STEP file: ``parts(id)`` gives ``{TYPE: args}`` for a (complex) instance."""

    def __init__(self, path: str | Path, data: bytes | None = None):
        self.path = Path(path)
        if data is None:
            try:
                data = self.path.read_bytes()
            except OSError as exc:
                raise InputError(f"cannot read ({exc.strerror})", path=path) from exc
        if data.startswith(b"\xef\xbb\xbf"):
            data = data[3:]
        if b"/*" in data:
            data = _COMMENT.sub(b"", data)
        head = data[:4096].lstrip()
        if not head.startswith(b"ISO-10303-21;"):
            raise InputError("not a STEP file (no 'ISO-10303-21;' header)", path=path)
        start = data.find(b"DATA;")
        end = data.rfind(b"ENDSEC;")
        if start < 0 or end < start or not data.rstrip().endswith(b"END-ISO-10303-21;"):
            raise InputError("truncated STEP file (no complete DATA section / END-ISO-10303-21;)", path=path)
        self.header = data[:start].decode("latin-1")
        self._raw: dict = {}
        self._order: list = []
        self._simple: dict = {}
        self.junk = None  # the first text of the DATA section outside any instance (a syntax error), if any
        prev = start + 5
        for m in _ENTITY.finditer(data, start + 5, end):
            if self.junk is None and m.start() > prev and data[prev:m.start()].strip():
                self.junk = data[prev:m.start()].strip()[:60].decode("latin-1")
            prev = m.end()
            i = int(m.group(1))
            self._raw[i] = m.group(2)
            self._order.append(i)
            t = m.group(3)
            self._simple.setdefault(t, []).append(i)
        if self.junk is None and data[prev:end].strip():
            self.junk = data[prev:end].strip()[:60].decode("latin-1")
        self._cache: dict = {}
        self._by_type = None
        self._pos = None

    def syntax_problem(self) -> str | None:
        """A cheap whole-file syntax check (no full parse): text outside any instance, characters STEP does not
        allow outside strings, unbalanced or too deeply nested parentheses. The problem found, or None."""
        import numpy as np

        if self.junk is not None:
            return f"text outside any entity instance: '{self.junk}'"
        blob = b";".join(self._raw.values())  # quotes are balanced per instance: strings never span a ';' here
        if b"'" in blob:
            blob = _STRING.sub(b"''", blob)
        bad = _BAD_CHAR.search(blob)
        if bad:
            culprit = self._order[blob.count(b";", 0, bad.start())]
            return f"entity #{culprit}: character '{bad.group().decode('latin-1')}' is not allowed in STEP text"
        codes = np.frombuffer(blob, np.uint8)
        steps = (codes == ord("(")).astype(np.int32) - (codes == ord(")"))
        depth = np.cumsum(steps)
        if len(depth) and (depth.min() < 0 or depth[-1] != 0 or depth.max() > MAX_DEPTH):
            where = int(np.argmax(depth > MAX_DEPTH)) if depth.max() > MAX_DEPTH else (
                int(np.argmax(depth < 0)) if depth.min() < 0 else len(blob) - 1)
            culprit = self._order[min(blob.count(b";", 0, where), len(self._order) - 1)]
            if depth.max() > MAX_DEPTH:
                return f"entity #{culprit}: parameters nested more than {MAX_DEPTH} deep"
            return f"entity #{culprit}: unbalanced parentheses"
        return None

    def dangling_references(self) -> list:
        """``[(instance id, undefined id)]`` for every reference to an instance the file does not define."""
        refs = set(map(int, _REF.findall(b";".join(self._raw.values()))))
        if refs <= self._raw.keys():
            return []
        out = []
        for i in self._order:  # only for a damaged file: which instance refers to what (strings excluded)
            body = self._raw[i]
            if b"#" not in body:
                continue
            for r in map(int, _REF.findall(_STRING.sub(b"''", body) if b"'" in body else body)):
                if r not in self._raw:
                    out.append((i, r))
        return out

    @property
    def schema(self) -> str:
        """The FILE_SCHEMA name(s) of the header, upper case."""
        m = re.search(r"FILE_SCHEMA\s*\(\s*\((.*?)\)\s*\)", self.header, re.S)
        return m.group(1).replace("'", "").strip().upper() if m else ""

    def ids(self) -> list:
        """Entity ids in file order."""
        return self._order

    def __contains__(self, i: int) -> bool:
        return i in self._raw

    def type_names(self, i: int) -> tuple:
        """The type name(s) of an instance without parsing its arguments."""
        raw = self._raw[i].lstrip()
        if raw.startswith(b"("):
            return tuple(self.parts(i))
        return (raw[: raw.index(b"(")].strip().decode("latin-1"),)

    def _type_index(self) -> dict:
        if self._by_type is None:
            idx: dict = {}
            for t, ids in self._simple.items():
                if t:
                    idx[t.decode("latin-1").upper()] = ids
            for i in self._simple.get(b"", ()):  # complex instances: every partial type
                for t in self.type_names(i):
                    idx.setdefault(t, []).append(i)
            pos = self._position
            for t, ids in idx.items():
                if len(ids) > 1 and any(pos[a] > pos[b] for a, b in zip(ids, ids[1:])):
                    ids.sort(key=pos.__getitem__)
            self._by_type = idx
        return self._by_type

    def ids_of(self, *types: str) -> list:
        """Ids (file order) of every instance that is, or has as a partial type, one of ``types``."""
        idx = self._type_index()
        if len(types) == 1:
            return list(idx.get(types[0].upper(), ()))
        found = set()
        for t in types:
            found.update(idx.get(t.upper(), ()))
        pos = self._position
        return sorted(found, key=pos.__getitem__)

    def count(self, type_name: str) -> int:
        """Number of instances that are (or have the partial type) ``type_name``."""
        return len(self._type_index().get(type_name.upper(), ()))

    @property
    def _position(self) -> dict:
        if self._pos is None:
            self._pos = {i: k for k, i in enumerate(self._order)}
        return self._pos

    def position(self, i: int) -> int:
        """1-based position of instance ``i`` in the file (= its number in OCCT's STEP model)."""
        return self._position[i] + 1

    def parts(self, i: int) -> dict:
        """``{TYPE: args}`` of instance ``i`` (one entry for a simple instance, several for a complex one)."""
        got = self._cache.get(i)
        if got is None:
            text = self._raw[i].decode("latin-1")
            try:
                items = _parse(text)
            except ValueError as exc:
                raise InputError(f"entity #{i}: {exc}", path=self.path) from None
            if len(items) == 1 and isinstance(items[0], tuple) and not isinstance(items[0], Typed):
                items = list(items[0])
            got = {}
            for t in items:
                if isinstance(t, Typed):
                    got[t.type] = t.args
            self._cache[i] = got
        return got

    def args(self, i: int, type_name: str | None = None) -> tuple:
        """Arguments of instance ``i`` (of its partial type ``type_name`` for a complex instance)."""
        p = self.parts(i)
        if type_name is None:
            return next(iter(p.values()))
        return p[type_name]

    def has(self, i: int, type_name: str) -> bool:
        return i in self._raw and type_name in self.parts(i)


def _parse(text: str) -> list:
    """Parse a parameter list / complex instance body into nested tuples, Typed, Ref, str, float, enums."""
    pos = 0
    stack: list = [[]]
    kw_stack: list = [None]
    pending_kw = None
    n = len(text)
    while pos < n:
        m = _TOKEN.match(text, pos)
        if not m:
            if text[pos:].strip() == "":
                break
            raise ValueError(f"cannot parse STEP text near {text[pos:pos + 30]!r}")
        pos = m.end()
        kind = m.lastgroup
        tok = m.group(kind)
        if kind == "kw":
            pending_kw = tok
            continue
        if kind == "open":
            if len(stack) > MAX_DEPTH:
                raise ValueError(f"parameters nested more than {MAX_DEPTH} deep")
            stack.append([])
            kw_stack.append(pending_kw)
            pending_kw = None
            continue
        if kind == "close":
            if len(stack) == 1:
                raise ValueError(f"unbalanced ')' near {text[max(0, pos - 30):pos]!r}")
            items = stack.pop()
            kw = kw_stack.pop()
            stack[-1].append(Typed(kw, tuple(items)) if kw else tuple(items))
            continue
        if kind == "comma":
            continue
        if kind == "ref":
            val = Ref(int(tok[1:]))
        elif kind == "str":
            val = tok[1:-1].replace("''", "'")
        elif kind == "enum":
            val = tok
        elif kind == "num":
            val = float(tok)
        else:
            val = None
        stack[-1].append(val)
    if len(stack) != 1:
        raise ValueError(f"unbalanced '(' in {text[:30]!r}…")
    return stack[0]
