"""Exports: the plan.json contract, the I++ DME script grammar (tags, balanced sessions, scanner on/off around
each sweep, strokes), write/read round trip, resume points, duration estimate and the text summary."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.scanplan import plan_scan
from freecad_voxinspect.scanplan.program import (
    PREAMBLE,
    dme_program,
    goto_axes,
    parse_command,
    parse_error,
    parse_reply,
    plan_summary,
    plan_to_dict,
    program_duration,
    read_program,
    write_plan_json,
    write_program,
)

TOP_KEYS = ["orientations", "layout", "passes", "coverage", "time_s"]
ORIENTATION_KEYS = ["rank", "rotation", "stability", "visibility", "handling", "selected"]
LAYOUT_KEYS = ["cavity", "orientation", "position", "footprint"]
PASS_KEYS = ["orientation", "start", "end", "direction", "gain"]


@pytest.fixture(scope="module")
def plan(part_nominal):
    return plan_scan(part_nominal("latching_lever"), 3, samples=3000)


def test_plan_json_follows_the_contract(plan, tmp_path):
    path = write_plan_json(plan, tmp_path / "plan.json")
    doc = json.loads(path.read_text())
    assert list(doc) == TOP_KEYS
    assert [list(o) for o in doc["orientations"]] == [ORIENTATION_KEYS] * len(plan.orientations)
    assert all(list(p) == LAYOUT_KEYS for p in doc["layout"]) and all(list(p) == PASS_KEYS for p in doc["passes"])
    assert len(doc["layout"]) == 3 * len(plan.order)
    assert len(doc["passes"]) == sum(len(p.sweeps) for p in plan.passes)
    assert sum(o["selected"] for o in doc["orientations"]) == len(plan.order) == 3
    for o in doc["orientations"]:
        r = np.array(o["rotation"])
        assert r.shape == (3, 3) and np.allclose(r @ r.T, np.eye(3), atol=1e-8)
    for p in doc["passes"]:
        assert len(p["start"]) == len(p["end"]) == len(p["direction"]) == 3
        assert p["direction"][2] < 0 and np.linalg.norm(p["direction"]) == pytest.approx(1.0, abs=1e-8)
        assert p["orientation"] in plan.order and 0 < p["gain"] <= 1
    for p in doc["layout"]:
        assert len(p["position"]) == 2 and len(p["footprint"]) == 4
    assert 0.95 <= doc["coverage"] <= 1.0 and doc["time_s"] > 0
    assert doc == plan_to_dict(plan)
    # the rotation applied to the nominal puts the part on the table with z up
    first = next(o for o in doc["orientations"] if o["rank"] == plan.order[0])
    assert np.allclose(np.array(first["rotation"]), plan.orientation(plan.order[0]).rotation, atol=1e-9)


def test_dme_script_grammar(plan, tmp_path):
    program = dme_program(plan)
    text = write_program(program, tmp_path / "plan.dme").read_bytes().decode("ascii")
    lines = text.split("\r\n")
    assert lines[-1] == "" and all(lines[:-1])
    lines = lines[:-1]
    assert [ln[:5] for ln in lines] == [f"{i:05d}" for i in range(1, len(lines) + 1)]
    assert all(re.fullmatch(r"\d{5} [A-Za-z][A-Za-z0-9.]*\(.*\)", ln) for ln in lines)
    names = [parse_command(ln)[1] for ln in lines]
    # balanced sessions, one per selected orientation
    depth = 0
    for n in names:
        depth += (n == "StartSession") - (n == "EndSession")
        assert depth in (0, 1)
    assert depth == 0 and names.count("StartSession") == len(plan.order) and names[-1] == "EndSession"
    # the scanner is on during exactly one GoTo (the sweep), once per realised sweep
    on = [i for i, n in enumerate(names) if n == "ScannerOn"]
    assert len(on) == sum(len(p.sweeps) for p in plan.passes) == names.count("ScannerOff")
    for i in on:
        assert names[i + 1] == "GoTo" and names[i + 2] == "ScannerOff"
        assert "Speed" in lines[i - 1] and f"{plan.scanner.sweep_speed:.4f}"[:5] in lines[i - 1]
    origin, strokes = np.array(plan.table.origin), np.array(plan.cmm.strokes)
    for ln in lines:
        tag, name, args = parse_command(ln)
        if name == "GoTo":
            ax = goto_axes(args)
            assert ax and all(0 <= v <= strokes["XYZ".index(a)] for a, v in ax.items())
        elif name == "AlignTool":
            v = np.array([float(x) for x in args.split(",")[:3]])
            assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-5) and v[2] > 0  # tool vector tip → head
    # the sweep GoTos are the planned sweeps in machine coordinates
    first = plan.passes[0].sweeps[0]
    sweep_end = goto_axes(parse_command(lines[on[0] + 1])[2])
    assert [sweep_end[a] for a in "XYZ"] == pytest.approx(first[1] + origin, abs=1e-4)


def test_program_round_trip_units_and_resume_points(plan, tmp_path):
    program = dme_program(plan)
    back = read_program(write_program(program, tmp_path / "p.dme"))
    assert back.commands == program.commands and back.sessions == program.sessions and back.units == program.units
    a, b = program.units[3]
    assert program.commands[a + 1].startswith("AlignTool") and program.commands[b - 2] == "ScannerOff()"
    assert program.resume_point(a + 5) == a  # failure mid-sweep: redo the whole pass
    first = program.sessions[1][0]
    assert program.resume_point(first + 2) == first  # failure in the preamble: restart the session
    assert program.prelude(a) == list(range(0, PREAMBLE))
    assert program.prelude(first) == []


@pytest.mark.parametrize("broken,message", [
    ("00001 StartSession()\r\n00003 GoTo(X(1))\r\n00004 EndSession()\r\n", "line 2.*out of sequence"),
    ("00001 StartSession()\r\n00002 GoTo(X(1)\r\n", "line 2.*parenthes|line 2.*not an I"),
    ("00001 StartSession()\r\n00002 GoTo(X(1))\r\n", "no EndSession"),
    ("00001 GoTo(X(1))\r\n", "line 1.*outside a session"),
])
def test_read_program_names_the_bad_line(tmp_path, broken, message):
    path = tmp_path / "bad.dme"
    path.write_text(broken)
    with pytest.raises(InputError, match=message):
        read_program(path)


def test_reply_grammar():
    assert parse_reply("00012 &") == ("00012", "&", "")
    assert parse_reply("00012 %") == ("00012", "%", "")
    assert parse_reply('00012 # DMEVersion("1.4")') == ("00012", "#", 'DMEVersion("1.4")')
    tag, kind, text = parse_reply('00007 ! Error(2, 1009, "GoTo", "Machine error")')
    assert (tag, kind) == ("00007", "!") and parse_error(text) == (2, 1009, "GoTo", "Machine error")
    with pytest.raises(ValueError):
        parse_reply("7 &")
    with pytest.raises(ValueError):
        parse_command("00000 StartSession()")


def test_program_duration_matches_the_plan_estimate(plan):
    t = program_duration(dme_program(plan), plan.cmm)
    assert 0.8 * plan.time_s < t < 1.2 * plan.time_s


def test_summary_names_every_cavity_and_the_coverage(plan):
    text = plan_summary(plan)
    assert f"{plan.coverage:.1%}" in text and "Estimated acquisition time" in text
    for k in (1, 2, 3):
        assert f"cavity {k}:" in text
    assert text.count("selected #") == len(plan.order)
