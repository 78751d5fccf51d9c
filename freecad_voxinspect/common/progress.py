"""Progress reporting shared by the CLI (stderr: a tqdm bar on a terminal, one line per stage in a log) and
the GUI (FreeCAD's progress indicator).

Long functions take ``progress: ProgressFn`` and call it with a fraction in [0, 1] and a stage name; a
callback may raise :class:`Cancelled` to stop the work cleanly (the GUI's Cancel button does).
"""

from __future__ import annotations

import contextlib
import re
import sys
import time
from typing import Callable, Iterator, Optional, TextIO

from freecad_voxinspect.common.errors import VoxInspectError

ProgressFn = Callable[[float, str], None]


class Cancelled(VoxInspectError):
    """The user cancelled a long operation."""


def null_progress(fraction: float, stage: str) -> None:
    """Ignore progress (the default for library calls)."""


#: a running count in a stage name ("pose 3/200", "(4/8)"): the stage stays the same while it counts
_COUNTER = re.compile(r"\s*\(?\b\d+/\d+\b\)?")


class StageLines:
    """A progress callback for a log (stderr not a terminal): one line per stage, when it ends,
    ``voxinspect inspect: local plane fits done in 1.2 s``, and ``voxinspect inspect: finished in 5.3 s``.

    A stage is the name passed to the callback with its running counts taken out (``visibility of pose 3/200``
    is the stage ``visibility of pose``): repeated calls of one stage add no line. A name ending in ``done`` or
    ``failed`` marks an end, not a stage: ``cavity_4 done (4/8)`` is written as it comes and closes the open
    stage of the same item (``cavity_4: measure``); a bare ``done`` (a sub-step finished) only closes. A stage
    that ends within ``min_seconds`` of its start gets no line: that is a heading which only announces its
    sub-stages (inspect's ``segment``), not work — a "segment done in 0.0 s" line would be false.
    """

    def __init__(self, description: str, stream: TextIO, min_seconds: float = 0.002,
                 clock: Callable[[], float] = time.perf_counter):
        self.prefix = f"voxinspect {description}"
        self.stream, self.min_seconds, self.clock = stream, min_seconds, clock
        self.t0 = clock()
        self.stage: Optional[str] = None
        self.start = self.t0

    def _write(self, text: str) -> None:
        self.stream.write(f"{self.prefix}: {text}\n")
        self.stream.flush()

    def _close(self) -> None:
        if self.stage is not None:
            seconds = self.clock() - self.start
            if seconds >= self.min_seconds:
                self._write(f"{self.stage} done in {seconds:.1f} s")
        self.stage = None

    def __call__(self, fraction: float, stage: str) -> None:
        key = _COUNTER.sub("", stage).strip()
        if key == self.stage:
            return
        end = key == "done" or key.endswith((" done", " failed"))
        if end:
            item = key.rsplit(" ", 1)[0].rstrip(":") if key != "done" else ""
            if not item or self.stage == item or (self.stage or "").startswith((f"{item}:", f"{item} ")):
                self._close()
            if item and not key.endswith(": done"):
                self._write(stage)
            return
        self._close()
        self.stage, self.start = key, self.clock()

    def finish(self) -> None:
        """Close the open stage and write the total time."""
        self._close()
        self._write(f"finished in {self.clock() - self.t0:.1f} s")


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):  # no isatty, or a closed stream
        return False


@contextlib.contextmanager
def cli_progress(description: str, enabled: bool = True, stream: Optional[TextIO] = None) -> Iterator[ProgressFn]:
    """Progress on stderr (or ``stream``): on a terminal a tqdm bar, 0–100 %, whose postfix shows the current
    stage; otherwise (``2> log``, a pipe) one line per stage (:class:`StageLines`), no carriage returns. On an
    error nothing more is written: the command's own error line follows."""
    if not enabled:
        yield null_progress
        return
    stream = sys.stderr if stream is None else stream
    if not _is_terminal(stream):
        lines = StageLines(description, stream)
        yield lines
        lines(1.0, "done")
        lines.finish()
        return
    from tqdm import tqdm

    bar = tqdm(total=100, desc=description, file=stream, leave=True,
               bar_format="{desc}: {percentage:3.0f}%|{bar:30}| {postfix}")

    def update(fraction: float, stage: str) -> None:
        target = int(round(max(0.0, min(1.0, fraction)) * 100))
        if target > bar.n:
            bar.update(target - bar.n)
        bar.set_postfix_str(stage, refresh=True)

    try:
        yield update
        update(1.0, "done")
    finally:
        bar.close()


def scaled(progress: ProgressFn, start: float, stop: float) -> ProgressFn:
    """A sub-progress mapping [0, 1] onto [start, stop] of ``progress`` (for nested stages)."""
    return lambda f, stage: progress(start + (stop - start) * f, stage)
