"""Progress reporting shared by the CLI (a tqdm bar on stderr) and the GUI (FreeCAD's progress indicator).

Long functions take ``progress: ProgressFn`` and call it with a fraction in [0, 1] and a stage name; a
callback may raise :class:`Cancelled` to stop the work cleanly (the GUI's Cancel button does).
"""

from __future__ import annotations

import contextlib
import sys
from typing import Callable, Iterator

from freecad_voxinspect.errors import VoxInspectError

ProgressFn = Callable[[float, str], None]


class Cancelled(VoxInspectError):
    """The user cancelled a long operation."""


def null_progress(fraction: float, stage: str) -> None:
    """Ignore progress (the default for library calls)."""


@contextlib.contextmanager
def cli_progress(description: str, enabled: bool = True) -> Iterator[ProgressFn]:
    """A tqdm bar on stderr, 0–100 %, whose postfix shows the current stage."""
    if not enabled:
        yield null_progress
        return
    from tqdm import tqdm

    bar = tqdm(total=100, desc=description, file=sys.stderr, leave=True,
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
