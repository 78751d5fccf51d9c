"""The tabular inspection protocol (industrial practice): CSV or XLSX with the header
``id,characteristic,features,nominal,lower,upper,datum``.

One row per characteristic: ``features`` lists faces (``Face3;Face5``), ``lower``/``upper`` are
deviations from ``nominal`` (``-0.05``, ``0.05``); for a geometric tolerance ``nominal`` is 0 (or
empty), ``lower`` empty and ``upper`` the zone width; ``datum`` is a face (``Face4``), a datum label
(``A``) or a frame ``A|B|C``. A row whose characteristic is ``datum`` defines a datum: ``id`` is the
label, ``features`` its faces (the writer emits these rows for the plan's datums, so a round trip
keeps them). Optional extra columns ``label``, ``modifiers`` (``;``-separated) and ``basic`` are read
if present. Blank rows and rows whose first cell starts with ``#`` are ignored. Every error names
the file, the row (spreadsheet numbering, header = row 1) and the column.

Numbers may use a decimal comma (``0,02``) unless it could as well separate thousands (``1,980``: refused
as ambiguous). An XLSX formula counts with the value the spreadsheet program stored; one stored without a
value (written by a script) is evaluated if it is simple arithmetic, else refused — never read as empty.
A protocol without any characteristic row is refused.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import re
from pathlib import Path
from typing import Iterable, Sequence

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.plan.model import (
    CHARACTERISTICS,
    Characteristic,
    Datum,
    Plan,
    face_range_text,
    is_face_name,
    is_geometric,
    normalise_characteristic,
    parse_datum_ref,
    unknown_faces,
)

log = logging.getLogger(__name__)

HEADER = ("id", "characteristic", "features", "nominal", "lower", "upper", "datum")
OPTIONAL = ("label", "modifiers", "basic")
DATUM_ROW = "datum"


def _error(path, row: int, column: str, message: str) -> InputError:
    exc = InputError(f"row {row}, column '{column}': {message}", path=path)
    exc.line, exc.field = row, column
    return exc


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    text = str(value).strip()
    if len(text) > 1 and text[0] == "'" and text[1] in "=+-@":  # the OWASP prefix our exports write
        return text[1:]
    return text


_THOUSANDS = re.compile(r"[+-]?[1-9]\d{0,2},\d{3}")  # 1,980: 1.980 with a decimal comma, or 1980?


def _number(text: str, path, row: int, column: str):
    if text == "":
        return None
    t = text.replace("\u2212", "-").replace(" ", "")
    if t.count(",") == 1 and "." not in t:
        if _THOUSANDS.fullmatch(t):
            raise _error(path, row, column, f"ambiguous number '{text}': a decimal comma "
                                            f"({t.replace(',', '.')}) or a thousands separator "
                                            f"({t.replace(',', '')})? write it with a decimal point")
        t = t.replace(",", ".")
    try:
        v = float(t)
    except ValueError:
        raise _error(path, row, column, f"not a number: '{text}'") from None
    if not math.isfinite(v):
        raise _error(path, row, column, f"not a finite number: '{text}'")
    return v


def _split(text: str, seps: str) -> list:
    return [p.strip() for p in re.split(f"[{re.escape(seps)}]", text) if p.strip()]


def _check_faces(names: Iterable[str], face_names, path, row: int, column: str) -> None:
    for n in names:
        if not is_face_name(n):
            raise _error(path, row, column, f"'{n}' is not a face name (expected Face1, Face2, …)")
    if face_names is not None:
        bad = unknown_faces(names, face_names)
        if bad:
            raise _error(path, row, column, f"unknown face {bad[0]} (valid: {face_range_text(face_names)})")


def plan_from_rows(rows: Sequence[tuple], path, source: str, face_names=None) -> Plan:
    """Build the plan from ``[(row number, [cells…])]`` whose first entry is the header row."""
    if not rows:
        raise InputError("empty protocol (no header row)", path=path)
    head_row, head = rows[0]
    names = [_cell(c).lower() for c in head]
    while names and names[-1] == "":
        names.pop()
    if len(names) == 1 and ";" in names[0]:
        raise _error(path, head_row, names[0], "the header is ';'-separated: use commas (features use ';')")
    missing = [c for c in HEADER if c not in names]
    if missing:
        raise _error(path, head_row, missing[0],
                     f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                     f"(header must be {','.join(HEADER)})")
    unknown = [c for c in names if c and c not in HEADER + OPTIONAL]
    if unknown:
        log.warning("%s: ignoring unknown column(s) %s", path, ", ".join(unknown))
    col = {c: names.index(c) for c in HEADER + OPTIONAL if c in names}
    chars, datums, seen = [], [], {}
    for rownum, cells in rows[1:]:
        cells = [_cell(c) for c in cells]
        if not any(cells) or cells[0].startswith("#"):
            continue

        def get(c: str) -> str:
            i = col.get(c)
            return cells[i] if i is not None and i < len(cells) else ""

        ident = get("id")
        if not ident:
            raise _error(path, rownum, "id", "empty id")
        if ident in seen:
            raise _error(path, rownum, "id", f"duplicate id '{ident}' (first used in row {seen[ident]})")
        seen[ident] = rownum
        kind_text = get("characteristic")
        kind = normalise_characteristic(kind_text)
        features = _split(get("features"), ";,")
        if kind == DATUM_ROW:
            if not features:
                raise _error(path, rownum, "features", f"datum {ident} has no face")
            _check_faces(features, face_names, path, rownum, "features")
            datums.append(Datum(label=ident, features=tuple(features)))
            continue
        if kind not in CHARACTERISTICS:
            raise _error(path, rownum, "characteristic",
                         f"unknown characteristic '{kind_text}' (known: {', '.join(CHARACTERISTICS)}, or 'datum')")
        if not features:
            raise _error(path, rownum, "features", "no face given (e.g. Face3 or Face3;Face5)")
        _check_faces(features, face_names, path, rownum, "features")
        nominal = _number(get("nominal"), path, rownum, "nominal")
        lower = _number(get("lower"), path, rownum, "lower")
        upper = _number(get("upper"), path, rownum, "upper")
        datum = tuple(_split(get("datum"), "|;"))
        for comp in datum:
            try:
                refs = parse_datum_ref(comp)
            except InputError:
                raise _error(path, rownum, "datum", f"cannot read datum reference '{comp}'") from None
            _check_faces([lab for lab, _ in refs if lab.lower().startswith("face")], face_names, path, rownum,
                         "datum")
        if is_geometric(kind):
            if upper is None:
                raise _error(path, rownum, "upper", f"{kind}: the zone width (upper) is missing")
            if upper < 0:
                raise _error(path, rownum, "upper", f"negative zone width {upper:g} for {kind}")
            if lower is not None:
                raise _error(path, rownum, "lower", f"{kind} is a geometric tolerance: leave lower empty "
                                                    "(upper is the zone width)")
            if nominal not in (None, 0.0):
                raise _error(path, rownum, "nominal", f"{kind} is a geometric tolerance: nominal must be 0 or empty")
            nominal = 0.0
        elif nominal is None:
            raise _error(path, rownum, "nominal", f"{kind} needs a nominal value")
        basic_text = get("basic").lower()
        try:
            ch = Characteristic(id=ident, characteristic=kind, features=tuple(features), nominal=nominal,
                                lower=lower, upper=upper, datums=datum,
                                modifiers=tuple(_split(get("modifiers"), ";")),
                                basic=basic_text in ("1", "true", "yes", "x", "basic"), label=get("label"))
        except InputError as exc:
            raise _error(path, rownum, exc.field or "id", str(exc)) from None
        chars.append(ch)
    if not chars:
        what = (f"only {len(datums)} datum row{'s' if len(datums) > 1 else ''}" if datums else
                "only the header row")
        exc = InputError(f"no characteristics in {path} ({what})")
        exc.path = path
        raise exc
    labels = {d.label for d in datums}
    for ch in chars:
        for comp in ch.datums:
            for lab, _ in parse_datum_ref(comp):
                if not is_face_name(lab) and lab not in labels and datums:
                    log.warning("%s: characteristic %s refers to datum '%s', not defined by a datum row",
                                path, ch.id, lab)
    return Plan(source=source, units="mm", characteristics=tuple(chars), datums=tuple(datums))


def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read ({exc.strerror})", path=path) from None
    for enc in ("utf-8-sig", "cp1252"):
        try:
            return data.decode(enc)
        except UnicodeDecodeError:
            continue
    raise InputError("not a text file", path=path)


def read_csv(path, face_names=None) -> Plan:
    """A plan from a CSV protocol; ``face_names`` (names or a count) enables the face check."""
    path = Path(path)
    text = _read_text(path)
    rows = [(i, r) for i, r in enumerate(csv.reader(io.StringIO(text)), start=1) if any(c.strip() for c in r)]
    return plan_from_rows(rows, path, "csv", face_names)


# --------------------------------------------------------------------------------- XLSX formulas
_FORMULA_TOKEN = re.compile(r"""\s*(?:
    (?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<ref>\$?[A-Za-z]{1,3}\$?[1-9]\d{0,6})(?![A-Za-z0-9_(!:.])
  | (?P<op>[-+*/()])
)""", re.X)
_MAX_FORMULA_DEPTH = 32    # parentheses / unary signs nested, and chains of referenced formulas
_MAX_FORMULA_LENGTH = 1000


class _FormulaError(Exception):
    """Why a formula cell cannot be evaluated (becomes an InputError naming sheet, row and column)."""


class _Sheet:
    """The cells of one sheet as stored values and as formulas; :meth:`evaluate` computes a formula cell whose
    stored value is missing when it is simple arithmetic (numbers, + - * /, parentheses, unary signs and
    references to numeric cells of this sheet) with a small recursive-descent parser — never ``eval``."""

    def __init__(self, title: str, values: list, formulas: list):
        self.title, self.values, self.formulas = title, values, formulas
        self._done: dict = {}

    def _raw(self, rows: list, r: int, c: int):
        return rows[r - 1][c - 1] if 0 < r <= len(rows) and 0 < c <= len(rows[r - 1]) else None

    def formula(self, r: int, c: int):
        f = self._raw(self.formulas, r, c)
        return f if isinstance(f, str) and f.startswith("=") else None

    def number(self, r: int, c: int, stack: tuple = ()) -> float:
        """The numeric value of cell (r, c) (1-based) as a referenced operand."""
        from openpyxl.utils import get_column_letter

        ref = f"{get_column_letter(c)}{r}"
        v = self._raw(self.values, r, c)
        if isinstance(v, bool):
            raise _FormulaError(f"it refers to {ref}, which is not a number ({v})")
        if isinstance(v, (int, float)):
            if not math.isfinite(v):
                raise _FormulaError(f"it refers to {ref}, which is not a finite number")
            return float(v)
        if self.formula(r, c) is not None and v is None:
            if ref in stack:
                raise _FormulaError(f"circular reference through {ref}")
            if len(stack) >= _MAX_FORMULA_DEPTH:
                raise _FormulaError("formula references nested too deeply")
            return self.evaluate(r, c, stack + (ref,))
        if v is None:
            raise _FormulaError(f"it refers to the empty cell {ref}")
        raise _FormulaError(f"it refers to {ref}, which holds text ('{str(v)[:20]}'), not a number")

    def evaluate(self, r: int, c: int, stack: tuple = ()) -> float:
        """The value of the formula in cell (r, c); _FormulaError if it is not simple arithmetic."""
        if (r, c) in self._done:
            return self._done[(r, c)]
        text = self.formula(r, c)[1:]
        if len(text) > _MAX_FORMULA_LENGTH:
            raise _FormulaError("the formula is too long")
        tokens, pos = [], 0
        while pos < len(text):
            m = _FORMULA_TOKEN.match(text, pos)
            if not m:
                if not text[pos:].strip():
                    break
                raise _FormulaError(f"'{text[pos:pos + 12]}' is not simple arithmetic (numbers, + - * /, "
                                    f"parentheses, cells of this sheet)")
            pos = m.end()
            tokens.append((m.lastgroup, m.group(m.lastgroup)))
        tokens.append(("end", ""))
        k = 0

        def peek():
            return tokens[k]

        def take():
            nonlocal k
            k += 1
            return tokens[k - 1]

        def expr(depth):
            if depth > _MAX_FORMULA_DEPTH:
                raise _FormulaError("the formula is nested too deeply")
            x = term(depth)
            while peek() in (("op", "+"), ("op", "-")):
                op = take()[1]
                y = term(depth)
                x = x + y if op == "+" else x - y
            return x

        def term(depth):
            x = factor(depth)
            while peek() in (("op", "*"), ("op", "/")):
                op = take()[1]
                y = factor(depth)
                if op == "/" and y == 0:
                    raise _FormulaError("division by zero (#DIV/0!)")
                x = x * y if op == "*" else x / y
            return x

        def factor(depth):
            if depth > _MAX_FORMULA_DEPTH:
                raise _FormulaError("the formula is nested too deeply")
            kind, tok = take()
            if (kind, tok) in (("op", "-"), ("op", "+")):
                x = factor(depth + 1)
                return -x if tok == "-" else x
            if kind == "num":
                return float(tok)
            if kind == "ref":
                from openpyxl.utils import column_index_from_string

                m = re.fullmatch(r"\$?([A-Za-z]+)\$?(\d+)", tok)
                return self.number(int(m.group(2)), column_index_from_string(m.group(1).upper()), stack)
            if (kind, tok) == ("op", "("):
                x = expr(depth + 1)
                if take() != ("op", ")"):
                    raise _FormulaError("unbalanced parentheses")
                return x
            raise _FormulaError("incomplete formula" if kind == "end" else f"unexpected '{tok}'")

        value = expr(0)
        if peek()[0] != "end":
            raise _FormulaError(f"unexpected '{peek()[1]}'")
        if not math.isfinite(value):
            raise _FormulaError("the result is not a finite number")
        self._done[(r, c)] = value
        return value


def _resolve_formulas(path: Path, sheet: _Sheet, rows: list) -> list:
    """``rows`` with every formula cell that has no cached value replaced by its value; InputError naming the
    sheet, row and column for one that cannot be evaluated (never read as an empty cell)."""
    from openpyxl.utils import get_column_letter

    header = next((cells for _, cells in rows), [])
    out = []
    for rownum, cells in rows:
        cells = list(cells)
        for j, v in enumerate(cells):
            if v is not None or sheet.formula(rownum, j + 1) is None:
                continue
            try:
                cells[j] = sheet.evaluate(rownum, j + 1)
            except _FormulaError as exc:
                name = _cell(header[j]) if j < len(header) and _cell(header[j]) else get_column_letter(j + 1)
                err = InputError(f"sheet '{sheet.title}', row {rownum}, column '{name}' (cell "
                                 f"{get_column_letter(j + 1)}{rownum}): the formula "
                                 f"'{sheet.formula(rownum, j + 1)[:60]}' has no stored value and cannot be "
                                 f"evaluated: {exc} (open and save the file in a spreadsheet program, or type "
                                 f"the value)", path=path)
                err.line, err.field = rownum, name
                raise err from None
        out.append((rownum, cells))
    return out


def _open_workbook(path: Path, data_only: bool):
    import openpyxl
    from openpyxl.utils.exceptions import InvalidFileException

    try:
        return openpyxl.load_workbook(str(path), read_only=True, data_only=data_only)
    except (InvalidFileException, OSError, KeyError, ValueError) as exc:
        raise InputError(f"not a readable XLSX workbook ({exc})", path=path) from None
    except Exception as exc:  # zipfile.BadZipFile and friends
        raise InputError(f"not a readable XLSX workbook ({type(exc).__name__}: {exc})", path=path) from None


def _sheet_rows(wb, path: Path, sheet: str | None):
    if sheet is not None:
        if sheet not in wb.sheetnames:
            raise InputError(f"no sheet '{sheet}' (sheets: {', '.join(wb.sheetnames)})", path=path)
        ws = wb[sheet]
    else:
        ws = wb["protocol"] if "protocol" in wb.sheetnames else wb.worksheets[0]
    return ws.title, [list(r) for r in ws.iter_rows(values_only=True)]


def read_xlsx(path, face_names=None, sheet: str | None = None) -> Plan:
    """A plan from the first (or the named) sheet of an XLSX protocol.

    Formula cells count with the value the spreadsheet program stored; a formula stored without its value (a
    file written by a script) is evaluated when it is simple arithmetic, else refused naming sheet, row and
    column — never read as an empty cell."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path=path)
    wb = _open_workbook(path, data_only=True)
    try:
        title, values = _sheet_rows(wb, path, sheet)
    finally:
        wb.close()
    rows = []
    for i, cells in enumerate(values, start=1):
        if rows or any(c not in (None, "") for c in cells):
            rows.append((i, cells))
    if any(c is None for _, cells in rows for c in cells):  # formulas without a stored value read as None
        wb = _open_workbook(path, data_only=False)
        try:
            _, formulas = _sheet_rows(wb, path, title)
        finally:
            wb.close()
        formulas_sheet = _Sheet(title, values, formulas)
        if any(formulas_sheet.formula(r, j + 1) for r, cells in rows for j, c in enumerate(cells) if c is None):
            rows = _resolve_formulas(path, formulas_sheet, rows)
    return plan_from_rows(rows, path, "xlsx", face_names)


def read_protocol(path, face_names=None) -> Plan:
    """CSV (``.csv``/``.txt``) or XLSX (``.xlsx``/``.xlsm``) by suffix."""
    suffix = Path(path).suffix.lower()
    if suffix in (".xlsx", ".xlsm"):
        return read_xlsx(path, face_names)
    if suffix in (".csv", ".txt"):
        return read_csv(path, face_names)
    raise InputError(f"unknown protocol format '{suffix}' (use .csv or .xlsx)", path=path)


def _fmt(v) -> str:
    if v is None:
        return ""
    return f"{float(v):.10g}"


def plan_rows(plan: Plan) -> list:
    """The protocol rows of ``plan`` (header first); datums follow as ``datum`` rows."""
    rows = [list(HEADER)]
    for c in plan.characteristics:
        rows.append([c.id, c.characteristic, ";".join(c.features), _fmt(c.nominal), _fmt(c.lower), _fmt(c.upper),
                     "|".join(c.datums)])
    for d in plan.datums:
        feats = d.features or tuple(dict.fromkeys(f for t in d.targets for f in t.features))
        if feats:
            rows.append([d.label, DATUM_ROW, ";".join(feats), "", "", "", ""])
    return rows


def write_csv(plan: Plan, path) -> Path:
    """Write the plan as a CSV protocol."""
    from freecad_voxinspect.common.outputs import csv_text

    path = Path(path)
    rows = plan_rows(plan)
    text_cols = (0, 1, 2, 6)  # id, characteristic, features, datums: a leading = + - @ is quoted, read back as is
    safe = [rows[0]] + [[csv_text(v) if j in text_cols else v for j, v in enumerate(r)] for r in rows[1:]]
    with path.open("w", newline="", encoding="utf-8") as fh:
        csv.writer(fh, lineterminator="\n").writerows(safe)
    return path


def write_xlsx(plan: Plan, path) -> Path:
    """Write the plan as an XLSX protocol (sheet ``protocol``; numbers as numbers)."""
    import openpyxl

    path = Path(path)
    wb = openpyxl.Workbook()
    ws = wb.active
    ws.title = "protocol"
    for k, row in enumerate(plan_rows(plan)):
        if k == 0:
            ws.append(row)
            continue
        ws.append([float(v) if j in (3, 4, 5) and v != "" else v for j, v in enumerate(row)])
        for cell in ws[ws.max_row]:  # text stays text: an id like "=1+2" must not become a live formula
            if isinstance(cell.value, str):
                cell.data_type = "s"
                cell.quotePrefix = cell.value.startswith(("=", "+", "-", "@"))
    wb.save(str(path))
    return path


def write_protocol(plan: Plan, path) -> Path:
    """CSV or XLSX by suffix."""
    suffix = Path(path).suffix.lower()
    if suffix in (".xlsx", ".xlsm"):
        return write_xlsx(plan, path)
    return write_csv(plan, path)
