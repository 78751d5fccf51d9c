"""The SQLite campaign history: append-only records, the trend per characteristic and cavity, clear errors."""

from __future__ import annotations

import sqlite3

import pytest

from freecad_voxinspect import cli
from freecad_voxinspect.errors import InputError
from freecad_voxinspect.history import format_trend, history_trend, parts, record_campaign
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
