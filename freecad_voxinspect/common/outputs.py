"""Safe result files: one place where every command checks its output paths and writes them atomically.

- :func:`check_output` (before any work): the path must not be a folder, a device or pipe (``/dev/full``),
  nor one of the command's input files (compared resolved and with ``os.path.samefile``); a missing parent
  folder is created (as the commands always did), a parent that cannot be created or written is an error;
- :func:`atomic_write` (a file object) and :func:`atomic_path` (a temporary path with the target's suffix,
  for writers that take a path) write into a hidden temporary file in the target's folder and
  ``os.replace`` it over the target only when the writer finished: a crash, a kill or a full disk leaves
  the old file or no file, never a partial one. A failure removes the temporary file and becomes one
  :class:`OutputError` line naming the file;
- :func:`csv_text` neutralises spreadsheet formulas in text cells (OWASP CSV injection) and
  :func:`display_text` / :func:`xml_text` make labels safe for figures and XML 1.0.
"""

from __future__ import annotations

import contextlib
import os
import re
import stat
import tempfile
from pathlib import Path
from typing import Iterable, Iterator

from freecad_voxinspect.common.errors import InputError

#: characters a text cell must not start with in a CSV/XLSX export (OWASP "CSV injection")
FORMULA_START = ("=", "+", "-", "@", "\t", "\r", "\n")
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")
_XML_ILLEGAL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f\ufffe\uffff]|[\ud800-\udfff]")


class OutputError(InputError):
    """An output file cannot be written where the user asked (a folder, a device, an input, a full disk)."""


def _same(a: Path, b: Path) -> bool:
    try:
        if a.resolve() == b.resolve():
            return True
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_output(path, inputs: Iterable = (), field: str = "--out", *, outputs: Iterable = (),
                 mkdir: bool = True) -> Path:
    """``path`` as a Path once it is known to be writable as a result file; raises :class:`OutputError`.

    ``inputs``: the command's input files (None entries ignored) — an output never replaces one;
    ``outputs``: the other outputs already checked, so two options do not name the same file;
    ``mkdir``: create a missing parent folder now (else a missing parent is left to the writer)."""
    p = Path(os.fspath(path)).expanduser()
    if str(path) == "" or p.name in ("", ".", ".."):
        raise OutputError("not a file name", path=path, field=field)
    for inp in inputs:
        if inp is None or inp == "":
            continue
        if _same(p, Path(os.fspath(inp)).expanduser()):
            raise OutputError(f"is an input of this command; refusing to overwrite it (give another {field})",
                              path=p, field=field)
    for other in outputs:
        if other is not None and _same(p, Path(os.fspath(other))):
            raise OutputError("is named by two output options", path=p, field=field)
    try:
        st = p.stat()
    except (FileNotFoundError, NotADirectoryError):
        st = None
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror}", path=p, field=field) from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise OutputError("is a folder; give a file name", path=p, field=field)
        if not stat.S_ISREG(st.st_mode):
            raise OutputError("is not a regular file (a device or pipe); give a file name", path=p, field=field)
    parent = p.parent
    if parent.exists() and not parent.is_dir():
        raise OutputError(f"cannot write: {parent} is not a folder", path=p, field=field)
    if not mkdir and not parent.exists():
        return p
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create its folder: {exc.strerror}", path=p, field=field) from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write into the folder {parent}: permission denied", path=p, field=field)
    return p


def check_outputs(pairs: Iterable, inputs: Iterable = ()) -> dict:
    """{field: Path} for ``(field, path)`` pairs (None paths skipped), each checked by :func:`check_output`."""
    inputs = [i for i in inputs if i not in (None, "")]
    done: dict = {}
    for fld, path in pairs:
        if path in (None, ""):
            continue
        done[fld] = check_output(path, inputs, fld, outputs=done.values())
    return done


def _temp_name(path: Path) -> Path:
    fd, name = tempfile.mkstemp(prefix=f".{path.stem[:60]}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    return Path(name)


def _finish(tmp: Path, path: Path) -> None:
    umask = os.umask(0)
    os.umask(umask)
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
    except OSError:
        mode = 0o666 & ~umask
    os.chmod(tmp, mode)
    os.replace(tmp, path)


def _discard(tmp: Path) -> None:
    with contextlib.suppress(OSError):
        tmp.unlink()


@contextlib.contextmanager
def atomic_path(path, field: str | None = None) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix) to write to; renamed over ``path`` when the block ends
    normally and the file exists. On any exception the temporary file is removed; OSError → OutputError."""
    path = Path(os.fspath(path))
    try:
        tmp = _temp_name(path)
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror}", path=path, field=field) from None
    try:
        yield tmp
        if not tmp.is_file():
            raise OutputError("the writer produced no file", path=path, field=field)
        _finish(tmp, path)
    except OSError as exc:
        _discard(tmp)
        raise OutputError(f"cannot write: {exc.strerror or exc}", path=path, field=field) from None
    except InputError as exc:  # a writer's own error: name the file the user gave, not the temporary one
        _discard(tmp)
        if str(tmp) in str(exc):
            raise OutputError(str(exc).replace(str(tmp), str(path))) from None
        raise
    except BaseException:
        _discard(tmp)
        raise


@contextlib.contextmanager
def atomic_write(path, mode: str = "w", encoding: str | None = "utf-8", newline: str | None = None,
                 field: str | None = None):
    """``open(path, mode)`` that appears at ``path`` only complete (temp file + fsync + ``os.replace``)."""
    binary = "b" in mode
    with atomic_path(path, field) as tmp:
        with open(tmp, mode, encoding=None if binary else encoding, newline=None if binary else newline) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())


def write_text(path, text: str, field: str | None = None, encoding: str = "utf-8") -> Path:
    """Write ``text`` atomically; returns the path."""
    with atomic_write(path, "w", encoding=encoding, field=field) as fh:
        fh.write(text)
    return Path(path)


def remove_quietly(path) -> None:
    """Remove a stale output (a result that this run could not write must not survive from an older run)."""
    with contextlib.suppress(OSError):
        Path(path).unlink()


def csv_text(value) -> str:
    """A text cell for CSV: a leading ``= + - @`` (or tab/CR/LF) gets a ``'`` prefix so no spreadsheet runs it
    as a formula (OWASP); control characters become spaces. Use only for text, never for numbers."""
    s = "" if value is None else str(value)
    if s.startswith(FORMULA_START):
        s = "'" + s
    return _CONTROL.sub(" ", s)


def xml_text(value) -> str:
    """``value`` as text XML 1.0 accepts: forbidden characters (NUL, most control characters, lone
    surrogates) become U+FFFD."""
    return _XML_ILLEGAL.sub("\ufffd", "" if value is None else str(value))


def display_text(value, limit: int = 60) -> str:
    """A label for a figure or table: control characters shown as U+FFFD, cut to ``limit`` characters."""
    s = _CONTROL.sub("\ufffd", "" if value is None else str(value))
    return s if len(s) <= limit else s[:limit - 1] + "…"


def control_characters(text: str) -> list:
    """The control characters in ``text`` as ``\\xNN`` strings (empty when clean)."""
    return sorted({f"\\x{ord(c):02x}" for c in _CONTROL.findall(text or "")})


__all__ = ["OutputError", "check_output", "check_outputs", "atomic_path", "atomic_write", "write_text",
           "remove_quietly", "csv_text", "xml_text", "display_text", "control_characters"]
