"""The machine link: send an I++ DME program over a serial line or TCP with pyserial's ``serial_for_url``
(``/dev/ttyUSB0``, ``COM3``, ``socket://host:1294``, ``loop://``).

Commands go one at a time: write ``tag command``, then wait for the acknowledge (``tag &``) and the completion
(``tag %``). The deadlines are fixed when the command is sent — acknowledge within ``timeout``, completion within
``timeout`` plus twice the command's expected duration — and no reply extends them (a server repeating ``&``
cannot keep the link waiting). Data (``#``) lines are collected. Error replies (``!``) — for the command, for
another tag, or unsolicited events ``E0000 ! Error(severity, code, "method", "text")`` such as an emergency stop —
with severity ≥ 2 (I++ DME: 0 info, 1 warning, 2 and 3 errors, 9 fatal; an unparsable error counts as 9) stop
the run; lower severities are kept as warnings. Every failure raises :class:`LinkError` carrying ``completed``
(commands done, in order) and ``resume_at`` (where to restart: the start of the interrupted pass, so a sweep is
never half-acquired; a failure while replaying the preamble keeps the resume point of ``start``).
``send_program(..., start=err.resume_at)`` opens a new connection, replays the session preamble
(``StartSession``, ``ClearAllErrors``, tool, speed, safe height) and continues. A :class:`ResumeState` given as
``state`` keeps the resume point across runs (and, with a path, in a JSON file written atomically at every pass
boundary and at every failure). Between sessions (orientations) ``before_session`` lets the operator turn the
samples.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import re
import tempfile
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from freecad_voxinspect.common.errors import InputError, VoxInspectError
from freecad_voxinspect.common.progress import Cancelled, ProgressFn, null_progress
from freecad_voxinspect.scanplan.machine import CMM
from freecad_voxinspect.scanplan.program import DmeProgram, goto_axes, parse_error, parse_reply

log = logging.getLogger(__name__)
POLL_S = 0.02
MAX_LINE = 65536
MAX_COMMAND_S = 3600.0
STOP_SEVERITY = 2
STATE_FORMAT = "voxinspect-dme-resume/1"


class LinkError(VoxInspectError):
    """The machine did not run a command: ``kind`` is ``'error'`` (error reply), ``'timeout'`` or
    ``'connection'``; ``completed`` commands were done, restart with ``start=resume_at``."""

    def __init__(self, message: str, kind: str, completed: int, resume_at: int, reply: str = ""):
        super().__init__(message)
        self.kind, self.completed, self.resume_at, self.reply = kind, completed, resume_at, reply


@dataclass(frozen=True)
class LinkResult:
    """A finished run: commands completed (== total), data lines received and warnings (severity < 2)."""

    completed: int
    total: int
    data: tuple
    warnings: tuple


class _Garbage(Exception):
    """The byte stream is not I++ DME lines (internal; becomes a LinkError)."""


class _Lines:
    """Line reader over a pyserial port with deadlines (pyserial's own timeout is only the poll period)."""

    def __init__(self, port):
        self.port, self.buf = port, b""

    def readline(self, deadline: float) -> str | None:
        while True:
            if b"\n" in self.buf:
                line, self.buf = self.buf.split(b"\n", 1)
                return line.rstrip(b"\r").decode("ascii", "replace")
            if len(self.buf) > MAX_LINE:
                raise _Garbage(f"the machine sent a line longer than {MAX_LINE} bytes")
            if time.monotonic() > deadline:
                return None
            chunk = self.port.read(max(1, self.port.in_waiting))
            self.buf += chunk


def expected_durations(program: DmeProgram, cmm: CMM) -> list:
    """Expected duration (s) of each command, from its move length and the current speed, each at most
    ``MAX_COMMAND_S`` (a deadline is a bound: an absurd speed in the program must not make it endless).
    VoxInspectError naming the command if a number in it is malformed; speeds ≤ 0 are refused."""
    out, pos, speed = [], None, cmm.max_speed
    for i, c in enumerate(program.commands):
        name, _, args = c.partition("(")
        dt = 0.0
        try:
            if name == "SetProp":
                m = re.search(r"Speed\(\s*([-+0-9.eE]+)\s*\)", args)
                if m:
                    speed = float(m.group(1))
                    if not (speed > 0 and math.isfinite(speed)):
                        raise ValueError(f"speed {m.group(1)} is not a positive number")
            elif name == "AlignTool":
                dt = cmm.index_time_s
            elif name == "GoTo":
                ax = goto_axes(args)
                new = [ax.get(a, pos[k] if pos else 0.0) for k, a in enumerate("XYZ")]
                if pos is not None:
                    d = sum((a - b) ** 2 for a, b in zip(new, pos)) ** 0.5
                    dt = cmm.move_time(d, speed)
                pos = new
            elif name == "Home":
                dt = 60.0
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            raise VoxInspectError(f"command {program.tag(i)} {c[:60]}: {exc}") from None
        out.append(dt if dt <= MAX_COMMAND_S else MAX_COMMAND_S)  # NaN compares False: capped too
    return out


def program_digest(program: DmeProgram) -> str:
    """SHA-256 of the program's tagged text: a resume state belongs to exactly one program."""
    return hashlib.sha256(program.text().encode("ascii")).hexdigest()


def pass_number(program: DmeProgram, index: int) -> int:
    """1-based number of the first pass unit that is not finished when the run restarts at ``index``
    (``len(units) + 1`` when every pass is done)."""
    return next((u + 1 for u, (_a, b) in enumerate(program.units) if b >= index), len(program.units) + 1)


@dataclass
class ResumeState:
    """Where a run of one program stands, kept across runs: ``resume_at`` is the command index the next run starts
    at (the start of the first unfinished pass), ``completed`` the commands done so far, ``status`` ``new``,
    ``running``, ``complete``, ``error``, ``timeout``, ``connection``, ``stopped`` or ``interrupted``. With a
    ``path`` every change is saved there as JSON (temporary file in the same folder + ``os.replace``, so the file
    is always whole). :func:`send_program` updates it after every command and on every failure; a failed
    reconnect (or a failure in the replayed preamble) leaves ``resume_at`` where it was."""

    digest: str
    total: int
    path: Path | None = None
    resume_at: int = 0
    completed: int = 0
    status: str = "new"
    message: str = ""
    url: str = ""
    passes: int = 0
    next_pass: int = 1
    updated: str = field(default="", compare=False)

    @classmethod
    def new(cls, program: DmeProgram, path=None) -> "ResumeState":
        return cls(digest=program_digest(program), total=len(program.commands),
                   path=Path(path) if path is not None else None, passes=len(program.units))

    @classmethod
    def load(cls, path, program: DmeProgram) -> "ResumeState":
        """Read a saved state for ``program``; InputError naming the file (and field) if it is unreadable,
        malformed or was written for another program."""
        path = Path(path)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError("no resume state (nothing was sent from this program yet): run without --resume",
                             path=path) from None
        except OSError as exc:
            raise InputError(f"cannot read the resume state: {exc.strerror}", path=path) from exc
        except (UnicodeDecodeError, ValueError) as exc:
            raise InputError(f"not a resume state (bad JSON: {exc})", path=path) from exc
        if not isinstance(doc, dict) or doc.get("format") != STATE_FORMAT:
            raise InputError(f"not a resume state (format is not {STATE_FORMAT!r})", path=path, field="format")
        n = len(program.commands)
        if doc.get("program_sha256") != program_digest(program):
            raise InputError("the resume state was written for another program (the program changed since the "
                             "interrupted run): run without --resume to start again", path=path,
                             field="program_sha256")
        for key in ("resume_at", "completed"):
            v = doc.get(key)
            if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= n:
                raise InputError(f"must be an integer in 0 … {n} (got {v!r})", path=path, field=key)
        state = cls.new(program, path)
        # an edited state pointing into a pass restarts that pass from its start (a sweep is never half-acquired)
        at = doc["resume_at"]
        state.resume_at, state.completed = (program.resume_point(at) if at < n else n), doc["completed"]
        state.status, state.message = str(doc.get("status", "")), str(doc.get("message", ""))
        state.url, state.updated = str(doc.get("url", "")), str(doc.get("updated", ""))
        state.next_pass = pass_number(program, state.resume_at)
        return state

    def to_dict(self) -> dict:
        return {"format": STATE_FORMAT, "program_sha256": self.digest, "total": self.total,
                "resume_at": self.resume_at, "resume_tag": f"{self.resume_at + 1:05d}" if self.resume_at < self.total
                else None, "next_pass": self.next_pass, "passes": self.passes, "completed": self.completed,
                "status": self.status, "message": self.message, "url": self.url, "updated": self.updated}

    def save(self) -> None:
        """Write the state atomically (no-op without a path); VoxInspectError naming the file if it cannot."""
        if self.path is None:
            return
        self.updated = datetime.now(timezone.utc).isoformat(timespec="seconds")
        text = json.dumps(self.to_dict(), indent=1) + "\n"
        folder = self.path.parent if str(self.path.parent) else Path(".")
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=folder)
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
            tmp = None
        except OSError as exc:
            raise InputError(f"cannot write the resume state: {exc.strerror or exc}", path=self.path) from exc
        finally:
            if tmp is not None:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass

    def record(self, program: DmeProgram | None = None, **changes) -> None:
        """Apply ``changes`` and save if the position, status, url or message changed."""
        before = (self.resume_at, self.completed, self.status, self.url)
        for k, v in changes.items():
            setattr(self, k, v)
        if program is not None:
            self.next_pass = pass_number(program, self.resume_at)
        if (self.resume_at, self.completed, self.status, self.url) != before or "message" in changes:
            self.save()


def is_resume_state(path) -> bool:
    """True if ``path`` holds a resume state (of any program), so that it may be replaced by a new one."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("format") == STATE_FORMAT


def _url_problem(url: str) -> str:
    """Why ``url`` cannot name a machine ('' if it may): pyserial's own messages for these are cryptic."""
    if not url.strip():
        return "no port given (socket://HOST:PORT or a serial port such as /dev/ttyUSB0)"
    if url.lower().startswith("socket://"):
        host, _, port = url[len("socket://"):].partition("/")[0].rpartition(":")
        if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
            return "a socket URL is socket://HOST:PORT with a port 1 … 65535"
    return ""


def _error_text(text: str) -> tuple:
    severity, code, method, message = parse_error(text)
    return severity, code, (message or text).strip()


def send_program(url: str, program: DmeProgram, *, start: int = 0, timeout: float = 5.0, baudrate: int = 115200,
                 cmm: CMM = CMM(), progress: ProgressFn = null_progress,
                 before_session: Callable[[int, int], None] | None = None,
                 on_data: Callable[[str, str], None] | None = None,
                 state: ResumeState | None = None,
                 on_complete: Callable[[int], None] | None = None) -> LinkResult:
    """Run ``program`` (from command index ``start``) on the I++ DME server at ``url``; see the module doc.
    ``before_session(k, rank)`` is called before every session but the first run; it may raise ``Cancelled``.
    ``state`` (a :class:`ResumeState` of this program) is updated as the run goes and on every failure;
    ``on_complete(index)`` is called after each command of the program (not of a replayed preamble) completed."""
    import serial

    n = len(program.commands)
    if not 0 <= start <= n:
        raise VoxInspectError(f"start {start} outside the program (0 … {n})")
    if not (timeout > 0 and timeout < float("inf")):
        raise VoxInspectError(f"timeout must be a positive number of seconds (got {timeout!r})")
    if state is not None and state.digest != program_digest(program):
        raise VoxInspectError("the resume state belongs to another program")
    durations = expected_durations(program, cmm)
    data, warnings = [], []
    completed = start
    current = start

    def resume_for(index: int) -> int:
        # the start of the interrupted pass; never before the first command not yet done in this run, so a
        # failure in the replayed preamble (index < start) keeps ``start``'s and a stop just after a pass's last
        # command does not send that pass again
        i = max(index, completed)
        return n if i >= n else program.resume_point(i)

    def fail(kind: str, message: str, index: int, reply: str = "") -> LinkError:
        err = LinkError(message, kind, completed, resume_for(index), reply)
        if state is not None:
            state.record(program, status=kind, resume_at=err.resume_at, message=message,
                         completed=max(state.completed, completed))
        return err

    if state is not None:
        state.record(program, status="running", resume_at=start, url=url, message="",
                     completed=max(min(state.completed, n), start))
    problem = _url_problem(url)
    if problem:
        raise fail("connection", f"cannot connect to {url!r}: {problem}", start)
    try:
        port = serial.serial_for_url(url, baudrate=baudrate, timeout=POLL_S, write_timeout=timeout)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise fail("connection", f"cannot connect to {url}: {exc}", start) from exc
    lines = _Lines(port)

    def handle(index: int, line: str, acked: bool) -> str:
        """Act on one reply line while command ``index`` runs: ``'ack'``, ``'done'`` or ``''``; raises on an
        error of severity ≥ 2 (the command's, another tag's or an event)."""
        tag, cmd = program.tag(index), program.commands[index]
        if not line.strip():
            return ""
        try:
            rtag, kind, text = parse_reply(line)
        except ValueError:
            log.info("ignored line from %s: %r", url, line)
            return ""
        if kind == "!":
            severity, code, message = _error_text(text)
            if severity < STOP_SEVERITY:
                warnings.append(f"{tag} {cmd}: {text}" if rtag == tag else f"{tag} {cmd}: {rtag} {text}")
                return ""
            if rtag == tag:
                msg = f"{url}: the machine refused {tag} {cmd}: {message} (severity {severity}, error {code:04d})"
            else:
                source = "an error event" if rtag.startswith("E") else f"an error for tag {rtag}"
                msg = (f"{url}: the machine reported {source} during {tag} {cmd}: {message} "
                       f"(severity {severity}, error {code:04d})")
            raise fail("error", msg, index, line)
        if rtag.startswith("E"):
            data.append(line)
            return ""
        if rtag != tag:
            log.info("ignored reply for another tag: %r", line)
            return ""
        if kind == "&":
            if acked:
                log.info("repeated acknowledge from %s: %r", url, line)
            return "ack"
        if kind == "#":
            data.append(text)
            if on_data:
                on_data(tag, text)
            return ""
        return "done"  # kind == "%"

    def run(index: int) -> None:
        tag, cmd = program.tag(index), program.commands[index]
        port.write(f"{tag} {cmd}\r\n".encode("ascii"))
        port.flush()
        sent = time.monotonic()
        ack_deadline = sent + timeout  # both fixed now: no reply moves them
        done_deadline = ack_deadline + 2.0 * durations[index]
        acked = False
        while True:  # bounded: every pass reads at most POLL_S past the deadline, then stops
            deadline = done_deadline if acked else ack_deadline
            line = lines.readline(deadline)
            if line is not None:
                what = handle(index, line, acked)
                if what == "done":
                    return
                acked = acked or what == "ack"
            if line is None or time.monotonic() > (done_deadline if acked else ack_deadline):
                if acked:
                    raise fail("timeout", f"{url}: no complete for {tag} {cmd} within {done_deadline - sent:g} s "
                               f"of sending it (timeout {timeout:g} s + 2 × the expected {durations[index]:g} s)",
                               index)
                raise fail("timeout", f"{url}: no acknowledge for {tag} {cmd} within {timeout:g} s", index)

    try:
        todo = []
        if 0 < start < n:
            todo = program.prelude(start)
        todo += list(range(start, n))
        first_session = program.session_of(start) if start < n else None
        for index in todo:
            current = index
            k = program.session_of(index)
            if (before_session and index == program.sessions[k][0] and index >= start
                    and k != first_session):
                before_session(k, program.labels[k] if k < len(program.labels) else k + 1)
            progress(max(0, index) / max(n, 1), f"{program.tag(index)} {program.commands[index][:40]}")
            run(index)
            if index >= start:
                completed = index + 1
                if state is not None:
                    state.record(program, completed=max(state.completed, completed),
                                 resume_at=program.resume_point(completed) if completed < n else n)
                if on_complete:
                    on_complete(index)
        if state is not None:
            state.record(program, status="complete", resume_at=n, completed=n, message="")
        progress(1.0, "program complete")
        return LinkResult(completed=completed, total=n, data=tuple(data), warnings=tuple(warnings))
    except _Garbage as exc:
        raise fail("connection", f"{url}: {exc} at {program.tag(current)}", current) from None
    except Cancelled as exc:
        exc.completed, exc.resume_at = completed, resume_for(current)
        if state is not None:
            state.record(program, status="stopped", resume_at=exc.resume_at, message=str(exc),
                         completed=max(state.completed, completed))
        raise
    except KeyboardInterrupt:
        if state is not None:
            state.record(program, status="interrupted", resume_at=resume_for(current), message="interrupted",
                         completed=max(state.completed, completed))
        raise
    except (serial.SerialException, OSError) as exc:
        raise fail("connection", f"{url}: connection lost at {program.tag(current)} ({exc})", current) from exc
    finally:
        try:
            port.close()
        except Exception:  # noqa: BLE001 - closing a broken port must not hide the real error
            pass
