"""Guarded CAD reading: a damaged or hostile CAD file becomes one clear error, never a dead or hung process.

FreeCAD's ``Part.read`` and OpenCASCADE's STEP readers end the whole process on some bad files (a STEP with one
dangling reference or truncated with ``END-ISO-10303-21;`` re-added: exit 1 without a word; 200 000 nested
parentheses: segmentation fault), and FreeCAD's XML reader expands nested entities of an FCStd without bound.
Before such a file is read in this process it is therefore

* checked as text: a STEP through our own ISO 10303-21 reader (header, complete DATA section, every ``#id``
  defined), an FCStd as a zip whose XML has no DOCTYPE/ENTITY declarations and is well-formed;
* read once by the very reader that will read it here, in a child process with a time bound
  (``VOXINSPECT_CAD_TIMEOUT`` seconds, default 300): a crash, a silent exit or a timeout of the child is an
  :class:`~freecad_voxinspect.common.errors.InputError` naming the file.

The FreeCAD readers (``"freecad"``: ``Part.read``, ``"fcstd"``: ``FreeCAD.openDocument``) are the shell's: it
registers them with :func:`register_reader` when ``workbench.app`` is imported (this module never imports
the shell; a spawned child is told which module to import). The OCP readers (``step``, ``xcaf``, ``brep``) are here.

A file that passed is remembered by (path, size, modification time, reader) in this process and in the
environment handed to worker processes, so a batch pays for the check once.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

from freecad_voxinspect.common.errors import InputError

TIMEOUT_ENV = "VOXINSPECT_CAD_TIMEOUT"
DEFAULT_TIMEOUT = 300.0
VERIFIED_ENV = "VOXINSPECT_CAD_VERIFIED"
READERS = ("freecad", "fcstd", "step", "xcaf", "brep")
MAX_XML_BYTES = 256 * 2 ** 20  # an FCStd's Document.xml larger than this (uncompressed) is refused
_OK = "VOXINSPECT-CAD-OK"
_ERR = "VOXINSPECT-CAD-ERROR"
_ANSI = re.compile(r"\x1b\[[0-9;]*m")

_verified: set = set()

#: the readers the FreeCAD shell registers (``workbench.app``): name -> (read(reader, path) -> faces,
#: preload() or None, provider module imported by a spawned child)
SHELL_READERS = ("freecad", "fcstd")
_EXTERNAL: dict = {}


def register_reader(name: str, read, preload=None, provider: str | None = None) -> None:
    """Register the child-read function of ``name`` (one of :data:`SHELL_READERS`): ``read(name, path)`` returns
    the number of faces read; ``preload()`` imports what it needs before a fork; ``provider``: the module a
    spawned child imports to get it registered (default ``read.__module__``)."""
    if name not in SHELL_READERS:
        raise ValueError(f"unknown shell reader {name!r} (one of {SHELL_READERS})")
    _EXTERNAL[name] = (read, preload, provider or read.__module__)


def load_providers(names) -> None:
    """Import the modules that register readers (in a spawned child)."""
    import importlib

    for name in names:
        importlib.import_module(name)


def _key(path: Path, reader: str) -> str:
    st = path.stat()
    return f"{reader}|{path.resolve()}|{st.st_size}|{st.st_mtime_ns}"


def _is_verified(key: str) -> bool:
    if key in _verified:
        return True
    try:
        return key in json.loads(os.environ.get(VERIFIED_ENV, "[]"))
    except ValueError:
        return False


def _remember(key: str) -> None:
    _verified.add(key)
    try:
        known = json.loads(os.environ.get(VERIFIED_ENV, "[]"))
    except ValueError:
        known = []
    if key not in known:
        os.environ[VERIFIED_ENV] = json.dumps((known + [key])[-32:])


def timeout() -> float:
    """The time bound of one guarded read (``VOXINSPECT_CAD_TIMEOUT``, seconds)."""
    text = os.environ.get(TIMEOUT_ENV, "")
    try:
        value = float(text) if text else DEFAULT_TIMEOUT
    except ValueError:
        raise InputError(f"must be a number of seconds, got {text!r}", field=TIMEOUT_ENV) from None
    if not value > 0 or value != value or value == float("inf"):
        raise InputError(f"must be a positive number of seconds, got {text!r}", field=TIMEOUT_ENV)
    return value


# ----------------------------------------------------------------------------------------- text checks
def check_step_text(path, p21=None) -> None:
    """InputError unless ``path`` is a complete ISO 10303-21 file without syntax errors found by a cheap scan
    (:meth:`P21File.syntax_problem`) whose every ``#id`` reference is defined; ``p21``: the file already read."""
    from freecad_voxinspect.plan.p21 import P21File

    p = Path(path)
    key = _key(p, "p21")
    if _is_verified(key):
        return
    p21 = p21 if p21 is not None else P21File(p)
    problem = p21.syntax_problem()
    if problem:
        raise InputError(f"STEP syntax error: {problem}", path=path)
    missing = p21.dangling_references()
    if missing:
        src, ref = missing[0]
        more = f" ({len(missing)} such references)" if len(missing) > 1 else ""
        raise InputError(f"entity #{src} refers to #{ref}, which the file does not define{more}: a damaged or "
                         f"truncated STEP file", path=path)
    _remember(key)


def check_fcstd(path) -> None:
    """InputError unless ``path`` is a zip with a well-formed ``Document.xml`` and no XML entity declarations
    (nested entities make FreeCAD's reader expand without bound: the 'billion laughs')."""
    import xml.etree.ElementTree as ET

    p = Path(path)
    key = _key(p, "fcstd-xml")
    if _is_verified(key):
        return
    try:
        zf = zipfile.ZipFile(p)
    except (zipfile.BadZipFile, OSError) as exc:
        raise InputError(f"cannot open FreeCAD document (not a zip archive: {exc})", path=path) from None
    with zf:
        names = zf.namelist()
        if "Document.xml" not in names:
            raise InputError("cannot open FreeCAD document (no Document.xml inside)", path=path)
        for info in zf.infolist():
            if not info.filename.lower().endswith(".xml"):
                continue
            if info.file_size > MAX_XML_BYTES:
                raise InputError(f"{info.filename} is {info.file_size / 2 ** 20:.0f} MB uncompressed: refused "
                                 f"(limit {MAX_XML_BYTES // 2 ** 20} MB)", path=path)
            try:
                data = zf.read(info)
            except Exception as exc:  # zlib errors, CRC mismatch, …
                raise InputError(f"{info.filename} cannot be unpacked ({exc})", path=path) from None
            text = _xml_text(data)
            if re.search(r"<!\s*(DOCTYPE|ENTITY)", text, re.I):
                raise InputError(f"{info.filename} declares a DOCTYPE / XML entities, which a FreeCAD document "
                                 f"never does: refused (entity expansion could exhaust memory)", path=path)
            if info.filename == "Document.xml":
                try:
                    root = ET.fromstring(text)
                except ET.ParseError as exc:
                    raise InputError(f"Document.xml is not well-formed XML ({exc})", path=path) from None
                if root.tag != "Document":
                    raise InputError(f"not a FreeCAD document (Document.xml's root is <{root.tag[:40]}>)",
                                     path=path)
    _remember(key)


def _xml_text(data: bytes) -> str:
    """The XML text (UTF-8, or UTF-16/32 by byte-order mark) with the encoding declaration removed."""
    for bom, enc in ((b"\xef\xbb\xbf", "utf-8-sig"), (b"\xff\xfe\x00\x00", "utf-32"), (b"\x00\x00\xfe\xff", "utf-32"),
                     (b"\xff\xfe", "utf-16"), (b"\xfe\xff", "utf-16")):
        if data.startswith(bom):
            text = data.decode(enc, "replace")
            break
    else:
        text = data.decode("utf-8", "replace")
    return re.sub(r"^\s*<\?xml[^>]*\?>", "", text)


# ------------------------------------------------------------------------------------------ child read
def _python() -> str:
    exe = sys.executable or ""
    if os.path.basename(exe).lower().startswith("python"):
        return exe
    from freecad_voxinspect.common.interpreter import python_executable  # inside FreeCAD sys.executable is FreeCAD

    return python_executable()


def _hint(output: str) -> str:
    """The first error line OpenCASCADE printed (e.g. 'StepReaderData : Unresolved Reference'), if any."""
    for line in _ANSI.sub("", output).splitlines():
        line = line.strip(" *\t")
        if line.startswith("ERR ") or " ERR " in line:
            return " (" + " ".join(line.replace("ERR ", "", 1).split())[:100] + ")"
    return ""


def check_in_child(path, reader: str) -> None:
    """Read ``path`` with ``reader`` in a child process (see the module text); InputError if the child crashes,
    exits without a result, reports an error or runs out of time."""
    if reader not in READERS:
        raise ValueError(f"unknown reader {reader!r}")
    if reader in SHELL_READERS and reader not in _EXTERNAL:
        from freecad_voxinspect.nominal.readers import load_plugins, missing

        load_plugins()
        if reader not in _EXTERNAL:
            raise missing(path)
    if reader in _EXTERNAL and _EXTERNAL[reader][1] is not None:
        try:
            _EXTERNAL[reader][1]()  # the shell's preload: FreeCAD importable, or a one-line error naming the file
        except InputError as exc:
            raise InputError(str(exc), path=path) from None
    p = Path(path)
    key = _key(p, reader)
    if _is_verified(key):
        return
    limit = timeout()
    if _can_fork():
        code, text = _forked_read(p, reader, limit)
    else:
        code, text = _spawned_read(p, reader, limit)
    lines = [ln for ln in text.splitlines() if ln.startswith((_OK, _ERR))]
    if code == 0 and lines and lines[-1].startswith(_OK):
        _remember(key)
        return
    if lines and lines[-1].startswith(_ERR):
        raise InputError(f"cannot read CAD file ({lines[-1][len(_ERR):].strip()})", path=path)
    if code is None:
        raise InputError(f"reading this CAD file took longer than {limit:g} s: refused (a damaged or hostile "
                         f"file? {TIMEOUT_ENV} sets the bound)", path=path)
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        raise InputError(f"the CAD reader crashed on this file ({name}){_hint(text)}: a damaged or hostile file",
                         path=path)
    raise InputError(f"the CAD reader died on this file without a result (exit code {code}){_hint(text)}: a "
                     f"damaged file (dangling references, truncated data?)", path=path)


def _can_fork() -> bool:
    """A forked child (no start-up cost: the reader's modules are already loaded) is used in a process that runs
    no other Python thread and no FreeCAD GUI;
    otherwise (or with ``VOXINSPECT_CAD_SPAWN`` set) a fresh interpreter is started. The child only reads the
    file and writes its verdict with ``os.write``."""
    import threading

    if not hasattr(os, "fork") or os.environ.get("VOXINSPECT_CAD_SPAWN"):
        return False
    if threading.active_count() > 1:  # any other thread (daemons too: tqdm's monitor, dask's, a pool's) may
        return False                   # hold a lock at fork time that the child then waits for forever
        # (seen in the full test run: a forked FreeCAD read hung until the time bound)
    gui = sys.modules.get("FreeCADGui")
    if gui is None:
        return True
    try:
        return not gui.getMainWindow()
    except Exception:  # FreeCADGui imported but no GUI up
        return True


def _preload(reader: str) -> None:
    """Import in this process what the reader needs, so the forked child starts reading at once."""
    if reader in _EXTERNAL:
        preload = _EXTERNAL[reader][1]
        if preload is not None:
            preload()
    else:
        import OCP.BRepTools  # noqa: F401
        import OCP.STEPCAFControl  # noqa: F401
        import OCP.STEPControl  # noqa: F401
        import OCP.TDocStd  # noqa: F401
        import OCP.TopExp  # noqa: F401


def _forked_read(p: Path, reader: str, limit: float) -> tuple:
    """(exit status or -signal, None on timeout; the child's output) of ``_read`` in a forked child."""
    import tempfile
    import time

    _preload(reader)
    with tempfile.TemporaryFile() as log:
        for stream in (sys.stdout, sys.stderr):  # nothing buffered may be written twice
            try:
                stream.flush()
            except (AttributeError, OSError, ValueError):
                pass
        pid = os.fork()
        if pid == 0:  # the child: never returns into the caller's code
            status = 0
            try:
                os.dup2(log.fileno(), 1)
                os.dup2(log.fileno(), 2)
                status = _child_main([reader, str(p)])
            except BaseException:
                status = 4
            finally:
                os._exit(status)
        deadline = time.monotonic() + limit
        code = None
        delay = 0.002
        try:
            while True:
                done, status = os.waitpid(pid, os.WNOHANG)
                if done:
                    code = os.waitstatus_to_exitcode(status)
                    break
                if time.monotonic() > deadline:
                    break
                time.sleep(delay)
                delay = min(delay * 2, 0.05)
        finally:
            if code is None:  # timed out, or interrupted (Ctrl-C): the child must not outlive the wait
                try:
                    os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
                except (ProcessLookupError, ChildProcessError):
                    pass
        log.seek(0)
        return code, log.read().decode("utf-8", "replace")


def _spawned_read(p: Path, reader: str, limit: float) -> tuple:
    """Like :func:`_forked_read` in a fresh interpreter (``python -m freecad_voxinspect.common.cadguard READER PATH
    [MODULE]``, MODULE: the one that registers a shell reader)."""
    env = dict(os.environ)
    package_root = str(Path(__file__).resolve().parents[2])  # the folder holding freecad_voxinspect/
    env["PYTHONPATH"] = os.pathsep.join([package_root] + [x for x in env.get("PYTHONPATH", "").split(os.pathsep)
                                                          if x])
    cmd = [_python(), "-m", "freecad_voxinspect.common.cadguard", reader, str(p.resolve())]
    if reader in _EXTERNAL:
        cmd.append(_EXTERNAL[reader][2])
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=env, start_new_session=True)
    except OSError as exc:
        raise InputError(f"cannot start the guarded CAD reader ({exc.strerror})", path=p) from None
    try:
        out, _ = proc.communicate(timeout=limit)
    except subprocess.TimeoutExpired:
        _kill(proc)
        return None, ""
    except BaseException:
        _kill(proc)
        raise
    return proc.returncode, out.decode("utf-8", "replace")


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (OSError, ProcessLookupError):
        proc.kill()
    proc.wait()


def guard(path, reader: str, p21=None) -> None:
    """Every check for reading ``path`` with ``reader`` in this process: the text checks for its type, then the
    child read (``p21``: the STEP file already read by :class:`~freecad_voxinspect.plan.p21.P21File`)."""
    suffix = Path(path).suffix.lower()
    if suffix in (".step", ".stp"):
        check_step_text(path, p21)
    elif suffix == ".fcstd":
        check_fcstd(path)
    check_in_child(path, reader)


# ------------------------------------------------------------------------------------------ the child
def _read(reader: str, path: str) -> int:
    """Read ``path`` as this process's caller would; returns the number of faces."""
    if reader in _EXTERNAL:
        return _EXTERNAL[reader][0](reader, path)
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp
    from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as IMap

    if reader == "brep":
        from OCP.BRep import BRep_Builder
        from OCP.BRepTools import BRepTools
        from OCP.TopoDS import TopoDS_Shape

        shape = TopoDS_Shape()
        if not BRepTools.Read_s(shape, path, BRep_Builder()):
            raise RuntimeError("not a readable BREP file")
    elif reader == "step":
        from OCP.STEPControl import STEPControl_Reader

        r = STEPControl_Reader()
        if r.ReadFile(path) != IFSelect_RetDone:
            raise RuntimeError("OpenCASCADE cannot read this STEP file")
        r.TransferRoots()
        shape = r.OneShape()
    else:
        from OCP.STEPCAFControl import STEPCAFControl_Reader
        from OCP.TCollection import TCollection_ExtendedString
        from OCP.TDocStd import TDocStd_Document

        doc = TDocStd_Document(TCollection_ExtendedString("XmlOcaf"))
        r = STEPCAFControl_Reader()
        r.SetGDTMode(True)
        if r.ReadFile(path) != IFSelect_RetDone:
            raise RuntimeError("OpenCASCADE cannot read this STEP file (syntax errors?)")
        r.Transfer(doc)
        return 0
    m = IMap()
    TopExp.MapShapes_s(shape, TopAbs_FACE, m)
    return m.Size()


def _child_main(argv) -> int:
    reader, path, *provider_modules = argv
    try:
        load_providers(provider_modules)  # a spawned child: the readers the parent had registered
        # run as ``python -m``, this module is ``__main__``; the providers registered into the package's module
        from freecad_voxinspect.common import cadguard as registered

        n = registered._read(reader, path)
    except Exception as exc:  # a Python-level error of the reader: reported, the parent makes it an InputError
        msg = " ".join(str(exc).split()) or type(exc).__name__
        os.write(1, f"\n{_ERR} {msg[:300]}\n".encode("utf-8", "replace"))  # fd 1: sys.stdout may be redirected
        return 3
    os.write(1, f"\n{_OK} {n}\n".encode())
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
