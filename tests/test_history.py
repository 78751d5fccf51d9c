"""The SQLite campaign history: append-only records, the trend per characteristic and cavity, clear errors."""

from __future__ import annotations

import sqlite3

import pytest

from freecad_voxinspect import cli
from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.pipeline.history import format_trend, history_trend, parts, record_campaign
from freecad_voxinspect.report import CavityOutcome, summarize

PLAN = [
    {"id": "1", "characteristic": "diameter", "features": ["Face7"], "nominal": 2.0, "lower": -0.02, "upper": 0.02},
    {"id": "2", "characteristic": "flatness", "features": ["Face5"], "nominal": 0.0, "lower": None, "upper": 0.02},
]


def _summary(values: dict, part: str = "latching_lever", broken: tuple = ()):
    """A summary from results dicts: ``values[cavity] = (pin diameter, flatness)``."""
    outs = []
    for cav, (d, f) in values.items():
        chars = []
        for p, v in zip(PLAN, (d, f)):
            lo, hi = (1.98, 2.02) if p["id"] == "1" else (0.0, 0.02)
            verdict = "accept" if lo + 0.003 <= v <= hi - 0.003 else "reject" if v < lo - 0.003 or v > hi + 0.003 \
                else "undecided"
            chars.append({**p, "value": v, "uncertainty": 0.003, "verdict": verdict, "reason": "", "methods": {},
                          "points_used": 500})
        outs.append(CavityOutcome(cav, f"{cav}.ply", {"part": part, "scan": f"{cav}.ply", "points": 1000,
                                                       "alignment": {"matrix": [], "rms": 0.0}, "clusters": [],
                                                       "characteristics": chars, "timings": {}}))
    outs += [CavityOutcome(c, f"{c}.ply", None, "unreadable scan") for c in broken]
    return summarize(outs)


@pytest.fixture()
def db(tmp_path):
    """Two campaigns of one mould: T0, then T1 after correcting the undersized pin of cavity_2."""
    path = tmp_path / "hist" / "voxinspect.sqlite"
    t0 = _summary({"cavity_1": (2.001, 0.006), "cavity_2": (1.950, 0.007), "cavity_10": (2.004, 0.030)})
    t1 = _summary({"cavity_1": (2.002, 0.005), "cavity_2": (1.998, 0.006), "cavity_10": (2.003, 0.012)},
                  broken=("cavity_3",))
    c0 = record_campaign(path, t0, mould="M-204", date="2024-04-02T08:00:00", note="T0 first shots")
    c1 = record_campaign(path, t1, mould="M-204", date="2024-05-02T08:00:00", note="T1 pin 2 enlarged")
    assert (c0, c1) == (1, 2)
    return path


def test_every_run_is_appended_and_read_back_in_order(db):
    rows = history_trend(db, "latching_lever")
    # 3 cavities × 2 characteristics in T0, 4 × 2 in T1 (the broken cavity stored as not measured)
    assert len(rows) == 6 + 8
    keys = [(r.characteristic, r.cavity, r.date) for r in rows]
    assert keys == sorted(keys, key=lambda k: (int(k[0]), int(k[1].split("_")[1]), k[2]))  # natural order
    pin2 = [r for r in rows if r.characteristic == "1" and r.cavity == "cavity_2"]
    assert [(r.campaign, r.value, r.verdict, r.note) for r in pin2] == [
        (1, 1.95, "reject", "T0 first shots"), (2, 1.998, "accept", "T1 pin 2 enlarged")]
    assert all(r.mould == "M-204" and r.part == "latching_lever" for r in rows)
    broken = [r for r in rows if r.cavity == "cavity_3"]
    assert {(r.value, r.verdict) for r in broken} == {(None, "not measured")}
    flat = next(r for r in rows if r.characteristic == "2")
    assert (flat.kind, flat.lower_limit, flat.upper_limit) == ("flatness", 0.0, 0.02)
    with sqlite3.connect(db) as con:  # the flat view the issue describes
        cols = [d[1] for d in con.execute("PRAGMA table_info(history)")]
        assert {"part", "mould", "cavity", "campaign", "date", "note", "characteristic", "value",
                "verdict"} <= set(cols)
        assert con.execute("SELECT COUNT(*) FROM campaign").fetchone()[0] == 2


def test_filters_and_parts(db):
    record_campaign(db, _summary({"cavity_1": (2.0, 0.001)}, part="handle"), mould="H-8", date="2024-05-03")
    assert parts(db) == ["handle", "latching_lever"]
    rows = history_trend(db, "latching_lever", characteristic="1", cavity="cavity_10")
    assert [r.value for r in rows] == [2.004, 2.003]
    assert history_trend(db, "latching_lever", mould="H-8") == []
    assert len(history_trend(db, "handle")) == 2


def test_printed_trend_shows_values_verdicts_and_the_change(db):
    text = format_trend(history_trend(db, "latching_lever"))
    assert "2 campaign(s)" in text and "T1 pin 2 enlarged" in text
    assert "characteristic 1 (diameter) limits [1.9800, 2.0200]" in text
    assert "characteristic 2 (flatness) limits ≤ 0.0200" in text
    line = next(l for l in text.splitlines() if l.strip().startswith("cavity_2") and "1.9500" in l)
    assert "1.9500 ✗" in line and "1.9980 ✓" in line and line.rstrip().endswith("+0.0480")
    flat10 = [l for l in text.splitlines() if l.strip().startswith("cavity_10")][1]
    assert "0.0300 ✗" in flat10 and "0.0120 ✓" in flat10 and flat10.rstrip().endswith("-0.0180")


def test_history_cli_prints_the_trend(db, capsys):
    assert cli.main(["history", "--db", str(db), "--part", "latching_lever"]) == 0
    out = capsys.readouterr().out
    assert "1.9500 ✗" in out and "1.9980 ✓" in out
    assert cli.main(["history", "--db", str(db), "--part", "nothing"]) == 2
    err = capsys.readouterr().err
    assert "no campaign for part 'nothing'" in err and "latching_lever" in err


def test_bad_databases_give_clear_errors(tmp_path):
    with pytest.raises(InputError, match="no such history database"):
        history_trend(tmp_path / "missing.sqlite", "x")
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not sqlite at all" * 100)
    with pytest.raises(InputError, match="not an SQLite database"):
        history_trend(junk, "x")
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as con:
        con.execute("CREATE TABLE stuff (a)")
    with pytest.raises(InputError, match="not a voxinspect history"):
        record_campaign(other, _summary({"cavity_1": (2.0, 0.0)}))
    with pytest.raises(InputError, match="directory"):
        record_campaign(tmp_path, _summary({"cavity_1": (2.0, 0.0)}))


# ---- hostile databases and dates (issue 16) ----

LOCKER = """
import sqlite3, sys, time
con = sqlite3.connect(sys.argv[1], isolation_level=None)
con.execute("BEGIN EXCLUSIVE")
print("locked", flush=True)
time.sleep(60)
"""


@pytest.fixture()
def locked_db(db):
    """``db`` held under an exclusive lock by another process (as a second batch writing its campaign)."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", LOCKER, str(db)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "locked"
        yield db
    finally:
        proc.kill()
        proc.wait(timeout=10)


def test_a_locked_database_is_reported_as_locked_within_the_timeout(locked_db, monkeypatch):
    import time

    from freecad_voxinspect.pipeline import history

    monkeypatch.setattr(history, "LOCK_TIMEOUT", 0.5)
    for call in (lambda: record_campaign(locked_db, _summary({"cavity_1": (2.0, 0.0)}), date="2024-06-01"),
                 lambda: history_trend(locked_db, "latching_lever"),
                 lambda: history.check_db(locked_db)):
        t0 = time.monotonic()
        with pytest.raises(InputError) as exc:
            call()
        assert time.monotonic() - t0 < 5
        text = str(exc.value)
        assert "locked by another process" in text and "not an SQLite database" not in text
        assert str(locked_db) in text


def test_the_lock_released_the_campaign_is_recorded(db):
    cid = record_campaign(db, _summary({"cavity_1": (2.0, 0.0)}), date="2024-06-01")
    assert cid == 3


@pytest.mark.parametrize("date", ["yesterday", "2024-13-01", "2024-02-30", "02/05/2024", "2024-05-02T25:00",
                                  "2024-05-02; DROP TABLE campaign", "", "0001-01-01T00:00"])
def test_a_junk_date_is_refused_not_stored(db, date):
    with pytest.raises(InputError, match="not an ISO 8601 date"):
        record_campaign(db, _summary({"cavity_1": (2.0, 0.0)}), date=date)
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT COUNT(*) FROM campaign").fetchone()[0] == 2


@pytest.mark.parametrize("date", ["2024-05-02", "2024-05-02T10:00", "2024-05-02T10:00:30", "2024-05-02 10:00:30",
                                  "2024-05-02T10:00:30+02:00", "2024-05-02T10:00:30Z"])
def test_iso_dates_are_stored_as_given(tmp_path, date):
    from freecad_voxinspect.pipeline.history import parse_date

    assert parse_date(date) == date
    path = tmp_path / "h.sqlite"
    record_campaign(path, _summary({"cavity_1": (2.0, 0.0)}), date=date)
    assert [r.date for r in history_trend(path, "latching_lever")][0] == date


def test_an_identical_campaign_is_recorded_once(tmp_path):
    path = tmp_path / "h.sqlite"
    s = _summary({"cavity_1": (2.0, 0.001)})
    a = record_campaign(path, s, date="2024-06-01", fingerprint="f" * 64)
    b = record_campaign(path, s, date="2024-06-01", fingerprint="f" * 64)
    c = record_campaign(path, s, date="2024-06-01", fingerprint="e" * 64)
    assert (a, b, c) == (1, 1, 2)
    with sqlite3.connect(path) as con:
        assert con.execute("SELECT COUNT(*) FROM measurement").fetchone()[0] == 2 * 2


def test_a_version_1_history_gains_the_fingerprint_and_keeps_its_campaigns(tmp_path):
    from freecad_voxinspect.pipeline import history

    path = tmp_path / "v1.sqlite"
    old_schema = history._SCHEMA.replace(",\n    fingerprint TEXT NOT NULL DEFAULT ''", "")
    assert "fingerprint" not in old_schema
    with sqlite3.connect(path) as con:
        con.executescript(old_schema)
        con.execute("PRAGMA user_version = 1")
        con.execute("INSERT INTO campaign (part, mould, date, note, cad, plan, recorded) "
                    "VALUES ('latching_lever', 'M', '2024-01-01', 'old', '', '', '2024-01-01')")
    assert len(history_trend(path, "latching_lever")) == 0  # read-only use does not migrate
    cid = record_campaign(path, _summary({"cavity_1": (2.0, 0.001)}), date="2024-06-01", fingerprint="a" * 64)
    assert cid == 2
    with sqlite3.connect(path) as con:
        assert con.execute("PRAGMA user_version").fetchone()[0] == history.SCHEMA_VERSION
        assert con.execute("SELECT id, fingerprint FROM campaign ORDER BY id").fetchall() == [(1, ""), (2, "a" * 64)]
