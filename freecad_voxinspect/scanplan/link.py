"""The machine link: send an I++ DME program over a serial line or TCP with pyserial's ``serial_for_url``
(``/dev/ttyUSB0``, ``COM3``, ``socket://host:1294``, ``loop://``).

Commands go one at a time: write ``tag command``, wait for the acknowledge (``tag &``) within ``timeout``, then
for the completion (``tag %``) within ``timeout`` plus the command's expected duration; data (``#``) lines are
collected, error replies (``!``) with severity ≥ 2 stop the run. Every failure raises :class:`LinkError`
carrying ``completed`` (commands done, in order) and ``resume_at`` (where to restart: the start of the
interrupted pass, so a sweep is never half-acquired). ``send_program(..., start=err.resume_at)`` opens a new
connection, replays the session preamble (``StartSession``, ``ClearAllErrors``, tool, speed, safe height) and
continues. Between sessions (orientations) ``before_session`` lets the operator turn the samples.
"""

from __future__ import annotations

import logging
import re
import time
from dataclasses import dataclass
from typing import Callable

from freecad_voxinspect.errors import VoxInspectError
from freecad_voxinspect.progress import Cancelled, ProgressFn, null_progress
from freecad_voxinspect.scanplan.machine import CMM
from freecad_voxinspect.scanplan.program import DmeProgram, goto_axes, parse_error, parse_reply

log = logging.getLogger(__name__)
POLL_S = 0.02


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


class _Lines:
    """Line reader over a pyserial port with deadlines (pyserial's own timeout is only the poll period)."""

    def __init__(self, port):
        self.port, self.buf = port, b""

    def readline(self, deadline: float) -> str | None:
        while True:
            if b"\n" in self.buf:
                line, self.buf = self.buf.split(b"\n", 1)
                return line.rstrip(b"\r").decode("ascii", "replace")
            if time.monotonic() > deadline:
                return None
            chunk = self.port.read(max(1, self.port.in_waiting))
            self.buf += chunk


def _durations(program: DmeProgram, cmm: CMM) -> list:
    """Expected duration (s) of each command, from its move length and the current speed."""
    out, pos, speed = [], None, cmm.max_speed
    for c in program.commands:
        name, _, args = c.partition("(")
        dt = 0.0
        if name == "SetProp":
            m = re.search(r"Speed\(\s*([-+0-9.eE]+)\s*\)", args)
            speed = float(m.group(1)) if m else speed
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
        out.append(dt)
    return out


def send_program(url: str, program: DmeProgram, *, start: int = 0, timeout: float = 5.0, baudrate: int = 115200,
                 cmm: CMM = CMM(), progress: ProgressFn = null_progress,
                 before_session: Callable[[int, int], None] | None = None,
                 on_data: Callable[[str, str], None] | None = None) -> LinkResult:
    """Run ``program`` (from command index ``start``) on the I++ DME server at ``url``; see the module doc.
    ``before_session(k, rank)`` is called before every session but the first run; it may raise ``Cancelled``."""
    import serial

    n = len(program.commands)
    if not 0 <= start <= n:
        raise VoxInspectError(f"start {start} outside the program (0 … {n})")
    durations = _durations(program, cmm)
    data, warnings = [], []
    completed = start
    try:
        port = serial.serial_for_url(url, baudrate=baudrate, timeout=POLL_S, write_timeout=timeout)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise LinkError(f"cannot connect to {url}: {exc}", "connection", completed, start) from exc
    lines = _Lines(port)
    current = start

    def run(index: int) -> None:
        tag, cmd = program.tag(index), program.commands[index]
        port.write(f"{tag} {cmd}\r\n".encode("ascii"))
        port.flush()
        deadline = time.monotonic() + timeout
        acked = False
        while True:
            line = lines.readline(deadline)
            if line is None:
                what = "complete" if acked else "acknowledge"
                raise LinkError(f"{url}: no {what} for {tag} {cmd} within {timeout:g} s", "timeout",
                                completed, program.resume_point(index))
            if not line.strip():
                continue
            try:
                rtag, kind, text = parse_reply(line)
            except ValueError:
                log.info("ignored line from %s: %r", url, line)
                continue
            if rtag.startswith("E"):
                data.append(line)
                continue
            if rtag != tag:
                log.info("ignored reply for another tag: %r", line)
                continue
            if kind == "&":
                acked = True
                deadline = time.monotonic() + timeout + 2.0 * durations[index]
            elif kind == "#":
                data.append(text)
                if on_data:
                    on_data(tag, text)
            elif kind == "!":
                severity, code, method, message = parse_error(text)
                if severity < 2:
                    warnings.append(f"{tag} {cmd}: {text}")
                    continue
                raise LinkError(f"{url}: the machine refused {tag} {cmd}: {message or text} "
                                f"(severity {severity}, error {code:04d})", "error", completed,
                                program.resume_point(index), line)
            elif kind == "%":
                return

    try:
        todo = []
        if start > 0 and start < n:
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
        progress(1.0, "program complete")
        return LinkResult(completed=completed, total=n, data=tuple(data), warnings=tuple(warnings))
    except Cancelled as exc:
        exc.completed, exc.resume_at = completed, program.resume_point(min(current, n - 1))
        raise
    except (serial.SerialException, OSError) as exc:
        raise LinkError(f"{url}: connection lost at {program.tag(current)} ({exc})", "connection", completed,
                        program.resume_point(current)) from exc
    finally:
        try:
            port.close()
        except Exception:  # noqa: BLE001 - closing a broken port must not hide the real error
            pass
