"""Exports of a scan plan: the ``plan.json`` contract, an I++ DME command script and a readable summary.

The I++ DME script (VDMA 8722 text protocol, I++ DME 1.4 syntax) has one command per line, each prefixed with a
5-digit tag and a space. Each selected orientation is one *session* (``StartSession()`` … ``EndSession()``):
between sessions the operator turns every sample to the next pose. A session opens with a preamble
(``ClearAllErrors``, ``ChangeTool``, the travel speed, a move up to the safe height); each laser pass is a
restartable *unit*: travel at the safe height, ``AlignTool`` (I++ tool vector = tip → head, i.e. the reversed
beam), descend, sweep speed, ``ScannerOn()``, the sweep ``GoTo``, ``ScannerOff()``, travel speed, retract.
``ScannerOn``/``ScannerOff`` are the scanner extension (I++ DME has no laser-line command; servers map them).
Positions are machine coordinates (table coordinates + ``Table.origin``), mm; speeds mm/s.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from freecad_voxinspect.common.errors import InputError, VoxInspectError
from freecad_voxinspect.scanplan.machine import CMM

MAX_TAG = 99999
PREAMBLE = 5
COMMAND_RE = re.compile(r"^(\d{5}|E\d{4}) ([A-Za-z][A-Za-z0-9]*(?:\.[A-Za-z][A-Za-z0-9]*)*)\((.*)\)$")
REPLY_RE = re.compile(r"^(\d{5}|E\d{4}) ([&%#!])(?: (.*))?$")
ERROR_RE = re.compile(r"^Error\(\s*(\d+)\s*,\s*(\d+)\s*,\s*\"?([^,\"]*)\"?\s*,\s*\"?(.*?)\"?\s*\)$")
AXIS_RE = re.compile(r"\b([XYZ])\(\s*([-+0-9.eE]+)\s*\)")


# ----------------------------------------------------------------------------------------------- plan.json
def _r(x, nd: int = 4) -> list | float:
    return (np.round(np.asarray(x, float), nd) + 0.0).tolist()


def plan_json_text(doc: dict) -> str:
    """``plan.json`` text: one line per orientation, placement and pass, so it reads and diffs well."""
    out = ["{"]
    keys = list(doc)
    for i, key in enumerate(keys):
        value, comma = doc[key], "," if i < len(keys) - 1 else ""
        if isinstance(value, list):
            out.append(f' "{key}": [')
            out += [f"  {json.dumps(v)}{',' if j < len(value) - 1 else ''}" for j, v in enumerate(value)]
            out.append(f" ]{comma}")
        else:
            out.append(f' "{key}": {json.dumps(value)}{comma}')
    return "\n".join(out + ["}"]) + "\n"


def plan_to_dict(plan) -> dict:
    """The ``plan.json`` document (issue 6 contract): orientations (``rotation`` applied to the nominal, z up),
    layout and passes in table coordinates (mm; one entry per realised sweep, ``direction`` = laser beam,
    ``gain`` = surface fraction its pass newly acquired), ``coverage`` (surface fraction) and ``time_s``."""
    return {
        "orientations": [{"rank": o.rank, "rotation": _r(o.rotation, 9), "stability": round(o.stability, 6),
                          "visibility": round(o.visibility, 6), "handling": round(o.handling, 6),
                          "selected": bool(o.selected)} for o in plan.orientations],
        "layout": [{"cavity": p.cavity, "orientation": p.orientation, "position": _r(p.position),
                    "footprint": _r(p.footprint)} for p in plan.layout],
        "passes": [{"orientation": p.orientation, "start": _r(s0), "end": _r(s1), "direction": _r(p.direction, 9),
                    "gain": round(p.gain, 6)} for p in plan.passes for s0, s1 in p.sweeps],
        "coverage": round(plan.coverage, 6),
        "time_s": round(plan.time_s, 3),
    }


def write_plan_json(plan, path) -> Path:
    """Write ``plan.json``; returns the path."""
    path = Path(path)
    try:
        path.write_text(plan_json_text(plan_to_dict(plan)), encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot write the plan: {exc.strerror}", path=path) from exc
    return path


# ----------------------------------------------------------------------------------------------- I++ DME
@dataclass(frozen=True)
class DmeProgram:
    """I++ DME commands (without tags; command ``i`` has tag ``i + 1``), the sessions (one per orientation) and
    the restartable pass units as inclusive index ranges, and each session's orientation rank."""

    commands: tuple
    sessions: tuple
    units: tuple
    labels: tuple = ()

    def tag(self, index: int) -> str:
        return f"{index + 1:05d}"

    def lines(self) -> list:
        return [f"{self.tag(i)} {c}" for i, c in enumerate(self.commands)]

    def text(self) -> str:
        return "\r\n".join(self.lines()) + "\r\n"

    def session_of(self, index: int) -> int:
        for k, (a, b) in enumerate(self.sessions):
            if a <= index <= b:
                return k
        raise IndexError(f"command {index} is outside every session")

    def resume_point(self, index: int) -> int:
        """Where to restart after command ``index`` failed: the start of its pass unit, the start of its session
        if it failed in the preamble, else the command itself."""
        for a, b in self.units:
            if a <= index <= b:
                return a
        k = self.session_of(index)
        first = self.sessions[k][0]
        return first if index < first + PREAMBLE else index

    def prelude(self, index: int) -> list:
        """Indices to replay on a new connection before resuming at ``index`` (the session's preamble)."""
        first = self.sessions[self.session_of(index)][0]
        return [] if index == first else list(range(first, min(first + PREAMBLE, index)))


def _fmt(x: float) -> str:
    return f"{x:.4f}".rstrip("0").rstrip(".") if abs(x) >= 5e-5 else "0"


def _goto(p, axes: str = "XYZ") -> str:
    return "GoTo(" + ", ".join(f"{a}({_fmt(float(v))})" for a, v in zip("XYZ", p) if a in axes) + ")"


def dme_program(plan) -> DmeProgram:
    """The I++ DME script of a plan (machine coordinates); raises VoxInspectError if a move leaves the strokes."""
    cmm, scanner = plan.cmm, plan.scanner
    origin = np.asarray(plan.table.origin, float)
    strokes = np.asarray(cmm.strokes, float)
    cmds, sessions, units, labels = [], [], [], []

    def machine(p):
        m = np.asarray(p, float) + origin
        if np.any(m < -1e-6) or np.any(m > strokes + 1e-6):
            raise VoxInspectError(f"position {np.round(m, 3).tolist()} is outside the CMM strokes "
                                  f"{strokes.tolist()} (table origin {origin.tolist()})")
        return m

    travel, sweep = _fmt(cmm.max_speed), _fmt(scanner.sweep_speed)
    for rank in plan.order:
        zs = plan.z_safe[rank]
        first = len(cmds)
        park = machine([0.0, 0.0, zs])
        cmds += ["StartSession()", "ClearAllErrors()", f'ChangeTool("{scanner.name}")',
                 f"SetProp(Tool.GoToPar.Speed({travel}))", _goto(park, "Z")]
        for p in (q for q in plan.passes if q.orientation == rank):
            tool = -p.direction
            for s0, s1 in p.sweeps:
                a = len(cmds)
                cmds += [_goto(machine([s0[0], s0[1], zs])),
                         "AlignTool({}, {}, {}, 0)".format(*(f"{round(float(v), 6) + 0.0:.6f}" for v in tool)),
                         _goto(machine(s0)), f"SetProp(Tool.GoToPar.Speed({sweep}))", "ScannerOn()",
                         _goto(machine(s1)), "ScannerOff()", f"SetProp(Tool.GoToPar.Speed({travel}))",
                         _goto(machine([s1[0], s1[1], zs]))]
                units.append((a, len(cmds) - 1))
        cmds += [_goto(park, "Z"), "EndSession()"]
        sessions.append((first, len(cmds) - 1))
        labels.append(rank)
    if len(cmds) > MAX_TAG:
        raise VoxInspectError(f"the program has {len(cmds)} commands, more than the {MAX_TAG} I++ DME tags")
    return DmeProgram(tuple(cmds), tuple(sessions), tuple(units), tuple(labels))


def parse_command(line: str) -> tuple:
    """``(tag, name, arguments)`` of a client command line; ValueError if it breaks the I++ DME grammar."""
    m = COMMAND_RE.match(line.rstrip("\r\n"))
    if not m:
        raise ValueError(f"not an I++ DME command (expected 'NNNNN Name(args)'): {line.strip()!r}")
    tag, name, args = m.groups()
    depth, in_str = 0, False
    for ch in args:
        if ch == '"':
            in_str = not in_str
        elif not in_str and ch == "(":
            depth += 1
        elif not in_str and ch == ")":
            depth -= 1
            if depth < 0:
                break
    if depth != 0 or in_str:
        raise ValueError(f"unbalanced parentheses or quotes in {line.strip()!r}")
    if tag == "00000":
        raise ValueError("tag 00000 is not allowed")
    return tag, name, args


def parse_reply(line: str) -> tuple:
    """``(tag, kind, text)`` of a server reply: kind ``&`` acknowledge, ``%`` complete, ``#`` data, ``!`` error."""
    m = REPLY_RE.match(line.rstrip("\r\n"))
    if not m:
        raise ValueError(f"not an I++ DME reply: {line.strip()!r}")
    tag, kind, text = m.groups()
    return tag, kind, text or ""


def parse_error(text: str) -> tuple:
    """``(severity, code, method, message)`` of an ``Error(...)`` reply body; severity 9 if unparsable."""
    m = ERROR_RE.match(text.strip())
    if not m:
        return 9, 0, "", text.strip()
    return int(m.group(1)), int(m.group(2)), m.group(3), m.group(4)


def goto_axes(args: str) -> dict:
    """Axis values of a ``GoTo`` argument list, e.g. ``{'X': 1.0, 'Z': 5.0}``."""
    return {a: float(v) for a, v in AXIS_RE.findall(args)}


def read_program(path) -> DmeProgram:
    """Read and validate an I++ DME script written by :func:`write_program` (tags consecutive from 00001,
    sessions balanced); errors name the file and line."""
    path = Path(path)
    try:
        raw = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise InputError(f"cannot read the program: {exc.strerror}", path=path) from exc
    except UnicodeDecodeError as exc:
        raise InputError("not a text file", path=path) from exc
    cmds, sessions, starts = [], [], []
    open_at = None
    for n, line in enumerate(raw, 1):
        if not line.strip():
            continue
        try:
            tag, name, args = parse_command(line)
        except ValueError as exc:
            raise InputError(str(exc), path=path, line=n) from exc
        if tag != f"{len(cmds) + 1:05d}":
            raise InputError(f"tag {tag} out of sequence (expected {len(cmds) + 1:05d})", path=path, line=n)
        i = len(cmds)
        cmds.append(f"{name}({args})")
        if name == "StartSession":
            if open_at is not None:
                raise InputError("StartSession() inside an open session", path=path, line=n)
            open_at = i
        elif open_at is None:
            raise InputError(f"{name}() outside a session (StartSession() first)", path=path, line=n)
        elif name == "EndSession":
            sessions.append((open_at, i))
            open_at = None
        elif name == "AlignTool":
            starts.append(i - 1)
    if open_at is not None:
        raise InputError("the last session has no EndSession()", path=path)
    # a unit runs from the travel GoTo before AlignTool to the retract GoTo after ScannerOff + speed SetProp
    fixed = []
    for a in starts:
        off = next((j for j in range(a, len(cmds)) if cmds[j].startswith("ScannerOff(")), a)
        fixed.append((a, min(off + 2, len(cmds) - 1)))
    return DmeProgram(tuple(cmds), tuple(sessions), tuple(fixed), tuple(range(1, len(sessions) + 1)))


def write_program(program: DmeProgram, path) -> Path:
    """Write the tagged script (CR LF line ends, as on the wire)."""
    path = Path(path)
    try:
        path.write_bytes(program.text().encode("ascii"))
    except OSError as exc:
        raise InputError(f"cannot write the program: {exc.strerror}", path=path) from exc
    return path


def program_duration(program: DmeProgram, cmm: CMM = CMM()) -> float:
    """Estimated execution time (s) of a program from its moves, speeds and head indexings."""
    pos, speed, tool, t = None, cmm.max_speed, None, 0.0
    for c in program.commands:
        name, _, args = c.partition("(")
        if name == "SetProp":
            m = re.search(r"Speed\(\s*([-+0-9.eE]+)\s*\)", args)
            if m:
                speed = float(m.group(1))
        elif name == "AlignTool":
            if args != tool:
                t += cmm.index_time_s
                tool = args
        elif name == "GoTo":
            ax = goto_axes(args)
            new = np.array([ax.get(a, np.nan if pos is None else pos[k]) for k, a in enumerate("XYZ")])
            if pos is not None:
                known = np.isfinite(new) & np.isfinite(pos)
                d = float(np.linalg.norm((new - pos)[known]))
                t += d / speed if speed < cmm.max_speed else cmm.move_time(d)
                new = np.where(np.isfinite(new), new, pos)
            pos = new
    return t


# ----------------------------------------------------------------------------------------------- summary
def plan_summary(plan) -> str:
    """A readable text summary of the plan for the operator."""
    out = [f"Scan plan for '{plan.part}': {plan.cavities} cavit{'y' if plan.cavities == 1 else 'ies'}, "
           f"table {plan.table.size[0]:g} x {plan.table.size[1]:g} mm, scanner {plan.scanner.name}, "
           f"CMM {plan.cmm.name}", "", "Orientations (rank: stability / visibility / handling, support, height):"]
    for o in plan.orientations:
        mark = f"selected #{plan.order.index(o.rank) + 1}" if o.selected else "not selected"
        out.append(f"  {o.rank}: {o.stability:6.3f} / {o.visibility:5.1%} / {o.handling:5.3f}, "
                   f"{o.support_area:9.1f} mm2, {o.height:7.2f} mm, footprint {o.footprint[0]:.1f} x "
                   f"{o.footprint[1]:.1f} mm  [{mark}]")
    out += ["", "Layout (table coordinates, mm):"]
    for rank in plan.order:
        out.append(f"  orientation {rank}:")
        for p in (q for q in plan.layout if q.orientation == rank):
            x0, y0, x1, y1 = p.footprint
            out.append(f"    cavity {p.cavity}: centre ({p.position[0]:.1f}, {p.position[1]:.1f}), "
                       f"footprint [{x0:.1f}, {y0:.1f}] - [{x1:.1f}, {y1:.1f}]")
    out += ["", "Passes (head tilt/azimuth, gain, sweeps):"]
    for rank in plan.order:
        mine = [p for p in plan.passes if p.orientation == rank]
        out.append(f"  orientation {rank}: {len(mine)} passes, {sum(len(p.sweeps) for p in mine)} sweeps, "
                   f"safe height {plan.z_safe[rank]:.1f} mm")
        for i, p in enumerate(mine, 1):
            out.append(f"    {i:3d}. A {p.tilt_deg:4.1f}° B {p.azimuth_deg:5.1f}°  +{p.gain:6.2%}  "
                       f"{len(p.sweeps)} sweep(s) of {float(np.linalg.norm(p.end - p.start)):.1f} mm")
    minutes = plan.time_s / 60
    out += ["", f"Coverage: {plan.coverage:.1%} of the surface ({plan.coverage_of_visible:.1%} of the "
            f"{plan.visible:.1%} visible in the selected orientations)",
            f"Estimated acquisition time: {plan.time_s:.0f} s ({math.floor(minutes)} min {plan.time_s % 60:02.0f} s)",
            f"Planning time: {plan.planning_s:.1f} s"]
    return "\n".join(out) + "\n"
