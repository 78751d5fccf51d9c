"""``voxinspect send``: send an I++ DME program (written by ``voxinspect plan --program``) to the machine over a
serial line or TCP, with the same guarantees as the API and the GUI: every command's deadline is a bound, an
error of severity ≥ 2 (also an unsolicited event such as an emergency stop) stops the run and says so, and the
resume point is kept in a state file so that ``--resume`` continues at the first unfinished pass.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from freecad_voxinspect.common.errors import InputError, VoxInspectError

STATE_SUFFIX = ".resume.json"
MAX_TIMEOUT_S = 3600.0

EPILOG = f"""\
resume state: after every command and on every failure the run's position is written to PROGRAM{STATE_SUFFIX}
beside the program (or to --state FILE), atomically (a temporary file in the same folder, then a rename), as
JSON: resume_at/resume_tag (the first command of the first unfinished pass), next_pass, completed, status
(running, complete, error, timeout, connection, stopped, interrupted), message and the program's SHA-256.
--resume reads it, refuses a state written for another program, replays the session preamble
(StartSession, ClearAllErrors, tool, speed, safe height) and continues at resume_tag: finished passes are
never sent again, an interrupted pass is sent again from its start. A failed reconnect keeps the resume point.
Without --resume the program is sent from the first command and the state starts afresh.

between sessions (orientations) the operator turns every sample: the command waits for Enter on stdin (q or
end of input stops, resumable); --no-pause goes on without waiting.

exit codes: 0 every command completed (summary line on stdout); 2 a bad program or state file, an
unreachable port, a timeout, a machine error or a stop (one line on stderr naming the command, the machine's
message and where --resume will continue); 130 interrupted (Ctrl-C; the state is saved).
"""


def _number(name: str, text: str, kind=float, limit: float = math.inf):
    """A positive finite number from an option, else InputError naming the option."""
    try:
        v = kind(text)
    except (TypeError, ValueError):
        raise InputError(f"must be a number (got {text!r})", field=name) from None
    if not (v > 0 and math.isfinite(v) and v <= limit):
        raise InputError(f"must be positive{f' and at most {limit:g}' if limit < math.inf else ''} (got {text!r})",
                         field=name)
    return v


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EPILOG
    parser.add_argument("program", help="I++ DME program to send (e.g. plan.dme from 'voxinspect plan --program')")
    parser.add_argument("--port", required=True,
                        help="the machine: socket://HOST:PORT (I++ DME over TCP, usually port 1294), a serial "
                             "port such as /dev/ttyUSB0 or COM3, or any pyserial URL")
    parser.add_argument("--resume", action="store_true",
                        help=f"continue an interrupted run at the first unfinished pass, from the state in "
                             f"PROGRAM{STATE_SUFFIX} (or --state); finished passes are not sent again")
    parser.add_argument("--state", default=None,
                        help=f"resume state file (default: the program's path + '{STATE_SUFFIX}', beside it)")
    parser.add_argument("--timeout", default="5",
                        help="seconds for each acknowledge; a completion may take this plus twice the command's "
                             "expected duration, counted from the moment the command is sent (default 5)")
    parser.add_argument("--baudrate", default="115200",
                        help="serial line speed (default 115200; ignored for socket://)")
    parser.add_argument("--no-pause", action="store_true",
                        help="do not wait for the operator between sessions (orientations)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def _say(text: str) -> None:
    print(f"voxinspect send: {text}", file=sys.stderr, flush=True)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _where(program, state, path: Path) -> str:
    """Where the run stands and where ``--resume`` goes on, for the error line."""
    n, units = len(program.commands), len(program.units)
    done = f"{state.completed}/{n} commands done"
    if state.resume_at >= n:
        return f"{done}; state in {path}"
    p = state.next_pass
    passes = f", pass {p}/{units}" if 0 < p <= units else ", every pass done" if units else ""
    return f"{done}; --resume continues at tag {state.resume_at + 1:05d}{passes}; state in {path}"


def run(args: argparse.Namespace) -> int:
    from freecad_voxinspect.common.progress import Cancelled
    from freecad_voxinspect.scanplan.link import LinkError, ResumeState, expected_durations, is_resume_state, send_program
    from freecad_voxinspect.scanplan.machine import CMM
    from freecad_voxinspect.scanplan.program import read_program

    timeout = _number("--timeout", args.timeout, float, MAX_TIMEOUT_S)
    baudrate = _number("--baudrate", args.baudrate, int)
    path = Path(args.program)
    if path.is_dir():
        raise InputError("is a folder, not an I++ DME program", path=path)
    program = read_program(path)
    n = len(program.commands)
    if n == 0:
        raise InputError("the program has no commands", path=path)
    try:
        expected_durations(program, CMM())
    except VoxInspectError as exc:
        raise InputError(str(exc), path=path) from None
    state_path = Path(args.state) if args.state else path.with_name(path.name + STATE_SUFFIX)
    if state_path.resolve() == path.resolve():
        raise InputError("the resume state cannot be the program itself", path=state_path, field="--state")

    if args.resume:
        state = ResumeState.load(state_path, program)
        if state.status == "complete" or state.resume_at >= n:
            print(f"{path}: nothing to resume, all {n} commands were completed (state {state_path}); "
                  f"run without --resume to send it again")
            return 0
        start = state.resume_at
    else:
        if state_path.exists() and not is_resume_state(state_path):
            raise InputError("exists and is not a voxinspect resume state: refusing to replace it (give another "
                             "--state)", path=state_path, field="--state" if args.state else None)
        try:
            old = ResumeState.load(state_path, program) if state_path.exists() else None
        except InputError:
            old = None  # the state of another program: replaced
        if old is not None and old.status != "complete" and old.resume_at > 0:
            _say(f"a previous run stopped at tag {old.resume_at + 1:05d} ({old.status}); sending from the start "
                 f"as asked (--resume would continue there)")
        state = ResumeState.new(program, state_path)
        start = 0
    state.save()  # the state file must be writable before anything moves

    sessions, units = program.sessions, program.units
    unit_end = {b: u for u, (_a, b) in enumerate(units)}
    session_start = {a: k for k, (a, _b) in enumerate(sessions)}

    def before_session(k: int, rank: int) -> None:
        text = (f"session {k + 1}/{len(sessions)}: turn every sample to its pose of orientation 'selected #{rank}' "
                f"(plan summary)")
        if args.no_pause:
            _say(text + " (--no-pause: going on)")
            return
        _say(text + ", then press Enter (q + Enter stops; --resume continues later)")
        line = sys.stdin.readline()
        if not line or line.strip().lower() in ("q", "quit", "stop"):
            why = "no operator input (end of stdin; --no-pause goes on without waiting)" if not line else "operator"
            raise Cancelled(f"stopped before session {k + 1}/{len(sessions)}: {why}")

    def on_complete(index: int) -> None:
        if args.quiet:
            return
        _say(f"[{index + 1:>{len(str(n))}}/{n}] {program.tag(index)} {program.commands[index][:70]} done")
        if index in unit_end:
            _say(f"pass {unit_end[index] + 1}/{len(units)} complete")

    t0 = time.monotonic()
    where = ""
    try:
        if start in session_start and session_start[start] > 0:
            k = session_start[start]
            before_session(k, program.labels[k] if k < len(program.labels) else k + 1)
        if not args.quiet:
            pre = program.prelude(start) if 0 < start < n else []
            what = (f"resuming at tag {start + 1:05d}" + (f" after replaying the session preamble (tags "
                    f"{pre[0] + 1:05d}-{pre[-1] + 1:05d})" if pre else "") + " of") if start else "sending"
            _say(f"{what} {path} ({n} commands, {len(units)} passes, {len(sessions)} sessions) to {args.port}")
        result = send_program(args.port, program, start=start, timeout=timeout, baudrate=baudrate,
                              before_session=before_session, state=state, on_complete=on_complete)
    except (LinkError, Cancelled) as exc:
        where = _where(program, state, state_path)
        raise VoxInspectError(_one_line(f"{exc}; {where}")) from None
    for w in result.warnings:
        _say(_one_line(f"machine warning: {w}"))
    print(f"{path}: sent to {args.port}: {result.completed - start} commands"
          + (f" (resumed at tag {start + 1:05d}, all {n} now done)" if start else f" of {n}")
          + f", {len(units)} passes, {len(sessions)} sessions complete in {time.monotonic() - t0:.1f} s, "
          f"{len(result.warnings)} warning(s)")
    return 0
