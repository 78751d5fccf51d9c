"""History of inspection campaigns in SQLite, so die corrections can be followed across campaigns.

Every batch run appends one ``campaign`` row (part, mould, date, operator note, CAD, plan) and one
``measurement`` row per cavity × characteristic (value, absolute limits, verdict, U). Nothing is ever
updated or deleted. The ``history`` view joins both — the flat table the issue asks for: part, mould,
cavity, campaign (date, note), characteristic, value, verdict. :func:`history_trend` reads it back and
:func:`format_trend` prints, per characteristic and cavity, the values of successive campaigns.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import re
import sqlite3
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.common.vocabulary import GEOMETRIC, VERDICT_MARKS
from freecad_voxinspect.results import limits_text

SCHEMA_VERSION = 2  # 2: campaign.fingerprint (an identical rerun is not recorded twice)
#: seconds to wait for a database another process holds locked before saying so (bounded, never a hang)
LOCK_TIMEOUT = 10.0
DEFAULT_DB_NAME = "voxinspect.sqlite"
MARKS = VERDICT_MARKS  # ✓ ✗ ? – ℹ

_SCHEMA = """
CREATE TABLE IF NOT EXISTS campaign (
    id       INTEGER PRIMARY KEY AUTOINCREMENT,
    part     TEXT NOT NULL,
    mould    TEXT NOT NULL DEFAULT '',
    date     TEXT NOT NULL,
    note     TEXT NOT NULL DEFAULT '',
    cad      TEXT NOT NULL DEFAULT '',
    plan     TEXT NOT NULL DEFAULT '',
    recorded TEXT NOT NULL,
    fingerprint TEXT NOT NULL DEFAULT ''
);
CREATE TABLE IF NOT EXISTS measurement (
    campaign_id    INTEGER NOT NULL REFERENCES campaign(id),
    cavity         TEXT NOT NULL,
    characteristic TEXT NOT NULL,
    kind           TEXT NOT NULL DEFAULT '',
    nominal        REAL,
    value          REAL,
    lower_limit    REAL,
    upper_limit    REAL,
    verdict        TEXT NOT NULL,
    uncertainty    REAL,
    reason         TEXT NOT NULL DEFAULT ''
);
CREATE INDEX IF NOT EXISTS measurement_by_campaign ON measurement(campaign_id);
CREATE INDEX IF NOT EXISTS campaign_by_part ON campaign(part, mould);
CREATE VIEW IF NOT EXISTS history AS
    SELECT c.part, c.mould, m.cavity, c.id AS campaign, c.date, c.note, m.characteristic, m.kind,
           m.value, m.verdict, m.lower_limit, m.upper_limit, m.uncertainty
    FROM measurement m JOIN campaign c ON c.id = m.campaign_id;
"""


@dataclass(frozen=True)
class TrendRow:
    """One value of one characteristic of one cavity in one campaign."""

    part: str
    mould: str
    cavity: str
    campaign: int
    date: str
    note: str
    characteristic: str
    kind: str
    value: float | None
    verdict: str
    lower_limit: float | None
    upper_limit: float | None


def _db_error(exc: sqlite3.Error, path: Path, timeout: float) -> InputError:
    """The user's view of an sqlite3 error: locked, unreadable, or not a database at all."""
    text = str(exc)
    low = text.lower()
    if "locked" in low or "busy" in low:
        return InputError(f"the history database is locked by another process (waited {timeout:g} s); "
                          "try again when that process has finished", path=path)
    if "not a database" in low or "malformed" in low or "encrypted" in low:
        return InputError(f"not an SQLite database ({text})", path=path)
    if "readonly" in low or "read-only" in low:
        return InputError("the history database is read-only", path=path)
    return InputError(f"cannot use the history database: {text}", path=path)


def _connect(db: str | Path, create: bool, timeout: float | None = None) -> sqlite3.Connection:
    path = Path(db)
    timeout = LOCK_TIMEOUT if timeout is None else float(timeout)
    if path.is_dir():
        raise InputError("is a directory, not a history database file", path=path)
    if path.exists() and not path.is_file():
        raise InputError("is not a regular file (a device or pipe), not a history database", path=path)
    if not create and not path.is_file():
        raise InputError("no such history database", path=path)
    if create:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create the folder of the history database: {exc.strerror}",
                             path=path) from None
    con = None
    try:
        con = sqlite3.connect(str(path), timeout=timeout)
        version = con.execute("PRAGMA user_version").fetchone()[0]
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type IN ('table','view')")}
        if tables and not {"campaign", "measurement"} <= tables:
            raise InputError("an SQLite database, but not a voxinspect history (no campaign/measurement tables)",
                             path=path)
        if version > SCHEMA_VERSION:
            raise InputError(f"history schema version {version} is newer than this voxinspect ({SCHEMA_VERSION})",
                             path=path)
        if create and not tables:
            con.executescript(_SCHEMA)
            con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            con.commit()
        elif create and version < SCHEMA_VERSION:
            cols = {r[1] for r in con.execute("PRAGMA table_info(campaign)")}
            with con:
                if "fingerprint" not in cols:
                    con.execute("ALTER TABLE campaign ADD COLUMN fingerprint TEXT NOT NULL DEFAULT ''")
                con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
    except sqlite3.Error as exc:
        if con is not None:
            con.close()
        raise _db_error(exc, path, timeout) from None
    except BaseException:
        if con is not None:
            con.close()
        raise
    return con


def check_db(db: str | Path) -> Path:
    """Open (create if missing) the history database and check its schema — before a batch does its work, so a
    bad ``--db`` is an error at once, not after every cavity was inspected."""
    path = Path(db)
    with closing(_connect(path, create=True)):
        pass
    return path


def parse_date(text: str | None, field: str = "--date") -> str | None:
    """``text`` if it is an ISO 8601 date or date-time (``2024-05-02``, ``2024-05-02T10:00[:00][+02:00]``),
    else a one-line error; None stays None (the campaign is dated now)."""
    if text is None:
        return None
    value = str(text).strip()
    try:
        if len(value) == 10:
            _dt.date.fromisoformat(value)
        else:
            parsed = _dt.datetime.fromisoformat(value.replace("Z", "+00:00") if value.endswith("Z") else value)
            if parsed.year < 1900:
                raise ValueError
    except ValueError:
        raise InputError(f"not an ISO 8601 date or date-time: {text!r} (e.g. 2024-05-02 or 2024-05-02T10:00)",
                         field=field) from None
    if not re.fullmatch(r"\d{4}-\d{2}-\d{2}([T ]\d{2}:\d{2}(:\d{2}(\.\d+)?)?(Z|[+-]\d{2}:?\d{2})?)?", value):
        raise InputError(f"not an ISO 8601 date or date-time: {text!r} (e.g. 2024-05-02 or 2024-05-02T10:00)",
                         field=field)
    return value


def now_iso() -> str:
    """The current local date and time, to the second (the default campaign date)."""
    return _dt.datetime.now().replace(microsecond=0).isoformat()


def find_campaign(db: str | Path, fingerprint: str) -> int | None:
    """The id of the campaign recorded with ``fingerprint`` (None if there is none or no database yet)."""
    if not fingerprint or not Path(db).is_file():
        return None
    with closing(_connect(db, create=True)) as con:
        try:
            row = con.execute("SELECT id FROM campaign WHERE fingerprint = ? ORDER BY id LIMIT 1",
                              (fingerprint,)).fetchone()
        except sqlite3.Error as exc:
            raise _db_error(exc, Path(db), LOCK_TIMEOUT) from None
    return None if row is None else int(row[0])


def record_campaign(db: str | Path, summary, *, part: str | None = None, mould: str = "",
                    date: str | None = None, note: str = "", cad: str = "", plan: str = "",
                    fingerprint: str = "") -> int:
    """Append one campaign with every measurement of ``summary`` (a report Summary); returns its id.
    ``fingerprint`` identifies the campaign's inputs (see :func:`campaign_fingerprint`): a campaign already
    recorded with the same one is not inserted again; its id is returned instead."""
    part = part or summary.part
    if not part:
        raise InputError("the campaign has no part name", field="part")
    date = parse_date(date, field="date") or now_iso()
    rows = [(m.cavity, m.characteristic, m.kind, m.nominal, m.value if m.measured else None, m.lower_limit,
             m.upper_limit, m.verdict, m.uncertainty, m.reason or "") for m in summary.measurements]
    with closing(_connect(db, create=True)) as con:
        try:
            with con:  # one transaction: a campaign is stored whole or not at all
                con.execute("BEGIN IMMEDIATE")  # the duplicate check and the insert see the same database
                if fingerprint:
                    row = con.execute("SELECT id FROM campaign WHERE fingerprint = ? ORDER BY id LIMIT 1",
                                      (fingerprint,)).fetchone()
                    if row is not None:
                        return int(row[0])
                cur = con.execute("INSERT INTO campaign (part, mould, date, note, cad, plan, recorded, fingerprint) "
                                  "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                                  (part, mould or "", date, note or "", str(cad or ""),
                                   str(plan or ""), now_iso(), fingerprint or ""))
                cid = int(cur.lastrowid)
                con.executemany("INSERT INTO measurement (campaign_id, cavity, characteristic, kind, nominal, "
                                "value, lower_limit, upper_limit, verdict, uncertainty, reason) "
                                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", [(cid,) + r for r in rows])
        except sqlite3.Error as exc:
            raise _db_error(exc, Path(db), LOCK_TIMEOUT) from None
    return cid


def file_digest(path: str | Path, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file's content (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def campaign_fingerprint(part: str, mould: str, date: str | None, cad, plan, scans: dict) -> str:
    """What makes two batch runs the same campaign: part, mould, the given date (none: any date), and the
    content of the CAD, the plan and every cavity's scan. ``scans``: {cavity: path}."""
    h = hashlib.sha256()
    items = [("part", part or ""), ("mould", mould or ""), ("date", date or ""),
             ("cad", file_digest(cad) if cad else ""), ("plan", file_digest(plan) if plan else "")]
    items += [(f"scan:{cav}", file_digest(p)) for cav, p in sorted(scans.items())]
    for k, v in items:
        h.update(f"{len(k)}:{k}={len(v)}:{v};".encode("utf-8"))
    return h.hexdigest()


def natural_key(text: str) -> tuple:
    """Sort key that puts "2" before "10" and "cavity_2" before "cavity_10"."""
    return tuple((0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", text) if t)


def parts(db: str | Path) -> list:
    """The part names that have campaigns in ``db``."""
    with closing(_connect(db, create=False)) as con:
        return [r[0] for r in con.execute("SELECT DISTINCT part FROM campaign ORDER BY part")]


def history_trend(db: str | Path, part: str, *, mould: str | None = None, characteristic: str | None = None,
                  cavity: str | None = None) -> list:
    """All :class:`TrendRow` of ``part``, ordered by characteristic, cavity, then campaign date."""
    sql = ("SELECT part, mould, cavity, campaign, date, note, characteristic, kind, value, verdict, "
           "lower_limit, upper_limit FROM history WHERE part = ?")
    args: list = [part]
    for col, val in (("mould", mould), ("characteristic", characteristic), ("cavity", cavity)):
        if val is not None:
            sql += f" AND {col} = ?"
            args.append(val)
    with closing(_connect(db, create=False)) as con:
        rows = [TrendRow(*r) for r in con.execute(sql, args)]
        if not rows:
            known = [r[0] for r in con.execute("SELECT DISTINCT part FROM campaign ORDER BY part")]
            if part not in known:
                raise InputError(f"no campaign for part '{part}' (parts in the database: "
                                 f"{', '.join(known) or 'none'})", path=db)
    rows.sort(key=lambda r: (natural_key(r.characteristic), natural_key(r.cavity), r.date, r.campaign))
    return rows


def _v(x: float | None) -> str:
    return "–" if x is None else f"{x:.4f}"


def format_trend(rows: Sequence[TrendRow]) -> str:
    """A printable trend: per characteristic, one line per cavity with the value and verdict of each
    campaign (columns in date order) and the change from the first to the last measured campaign."""
    if not rows:
        return "no measurements"
    campaigns = sorted({(r.date, r.campaign, r.note) for r in rows})
    col = {c[1]: i for i, c in enumerate(campaigns)}
    out = [f"part {rows[0].part}: {len(campaigns)} campaign(s)"]
    for i, (date, cid, note) in enumerate(campaigns, 1):
        out.append(f"  C{i} = campaign {cid}, {date}" + (f", {note}" if note else ""))
    chars: dict = {}
    for r in rows:
        chars.setdefault(r.characteristic, []).append(r)
    width = 12
    several_moulds = len({r.mould for r in rows}) > 1

    def name_of(mould: str, cav: str) -> str:
        return f"{cav} ({mould})" if several_moulds and mould else cav

    name_w = max(len("cavity"), *(len(name_of(r.mould, r.cavity)) for r in rows)) + 2
    for cid_, group in chars.items():
        latest = max(group, key=lambda r: (r.date, r.campaign))
        limits = limits_text(latest.lower_limit, latest.upper_limit, zone=latest.kind in GEOMETRIC)
        out.append("")
        out.append(f"characteristic {cid_} ({latest.kind}) limits {limits}")
        head = f"  {'cavity':<{name_w}}" + "".join(f"{'C' + str(i + 1):>{width}}" for i in range(len(campaigns)))
        out.append(head + f"{'change':>{width}}")
        by_cavity: dict = {}
        for r in group:
            by_cavity.setdefault((r.mould, r.cavity), []).append(r)
        for (mould, cav), rs in sorted(by_cavity.items(), key=lambda kv: (kv[0][0], natural_key(kv[0][1]))):
            cells = [""] * len(campaigns)
            for r in rs:
                cells[col[r.campaign]] = "n/m" if r.value is None else f"{_v(r.value)} {MARKS.get(r.verdict, '?')}"
            values = [r.value for r in sorted(rs, key=lambda r: (r.date, r.campaign)) if r.value is not None]
            change = f"{values[-1] - values[0]:+.4f}" if len(values) >= 2 else ""
            out.append(f"  {name_of(mould, cav):<{name_w}}" + "".join(f"{c:>{width}}" for c in cells)
                       + f"{change:>{width}}")
    return "\n".join(out)
