"""Shared fixtures: the thesis' case-study parts as nominal models and virtual scans, cached for the session.

``part_nominal("latching_lever")`` reads the part's nominal from ``tests/data/nominals/<name>.npz`` (written by
``tools/make_nominal_fixtures.py`` from ``workbench/app/parts.py``; identical numbers to a fresh FreeCAD
conversion), so the core tests need no FreeCAD; another deflection, and ``part_shape``, build the FreeCAD solid.
``part_scan("latching_lever", sigma=0.004)`` scans the nominal once per distinct argument set (defaults:
σ = 4 µm, 0.15 % outliers, random pose, seed 0). Fixtures hand out the cached objects: they are frozen
dataclasses, but their arrays are shared — copy before modifying them in a test.

Markers (``pyproject.toml``): ``freecad`` — the test needs FreeCAD (the shell's CAD readers are registered for it);
``gui`` — it needs the FreeCAD GUI. An unmarked (core) test runs with only the core's readers (``.npz``): a core
test that reads a STEP fails instead of passing through FreeCAD. ``VOXINSPECT_BLOCK_FREECAD=1`` blocks FreeCAD,
FreeCADGui, Part and PySide (``sys.modules[name] = None``) and skips the marked tests: the core suite must pass so
(``tests/test_layering.py`` runs a part of it that way).
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

#: ``VOXINSPECT_BLOCK_FREECAD=1``: the core tests run as on a machine without FreeCAD
BLOCK_ENV = "VOXINSPECT_BLOCK_FREECAD"
BLOCKED_MODULES = ("FreeCAD", "FreeCADGui", "Part", "PySide", "PySide2", "PySide6")
BLOCKED = os.environ.get(BLOCK_ENV, "") not in ("", "0")
if BLOCKED:
    for _name in BLOCKED_MODULES:
        sys.modules[_name] = None  # `import FreeCAD` raises ImportError

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# Property tests draw the same examples on every run (determinism; CI never meets a new random case).
settings.register_profile("voxinspect", derandomize=True, database=None)
settings.load_profile("voxinspect")

REPO = Path(__file__).resolve().parents[1]


#: the small public-domain / Boost-licensed test data in the repository (see each folder's SOURCE.md)
TEST_DATA = REPO / "tests" / "data"
NIST = TEST_DATA / "nist-pmi"          # NIST MBE PMI AP242 files (public domain)
QIF_SAMPLES = TEST_DATA / "qif-community"  # QIF 3.0 sample documents (Boost licence)
NOMINALS = TEST_DATA / "nominals"    # builtin parts' nominals as .npz (tools/make_nominal_fixtures.py)
FIXTURE_DEFLECTION = 0.02             # the deflection the .npz nominals were converted with
FIXTURE_FREECAD = ("0", "20")         # made with Debian 12's FreeCAD 0.20: 1.x (OCCT 7.8) numbers the faces of
#                                       some parts differently and tessellates a little differently


def fixtures_match_this_freecad() -> bool:
    """True unless a FreeCAD other than the fixtures' one is loaded in this process (then the nominals are
    converted from the solids, so their face names are those of the shapes that version builds)."""
    fc = sys.modules.get("FreeCAD")
    return fc is None or tuple(fc.Version()[:2]) == FIXTURE_FREECAD


def xvfb_run(screen: str = "1280x1024x24") -> list:
    """The ``xvfb-run`` command line for a GUI test: ``-a`` picks a free display, searching from a number of this
    pytest-xdist worker's own (two workers searching from :99 at once would both take it)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    start = 99 + 20 * int(re.sub(r"\D", "", worker) or 0)
    return ["xvfb-run", "-a", "-n", str(start), "-s", f"-screen 0 {screen}"]


#: ``../shared/data`` beside the repository: large or GPL data that the repository does not hold
SHARED = REPO.parent / "shared" / "data"


def shared_path(rel: str) -> Path:
    """``../shared/data/<rel>``, for tests on data that is too large or GPL for the repository.

    When the data set's folder (``rel``'s first part) is absent the test skips, saying which folder — a
    fresh clone without ``../shared`` still runs everything else. With ``$CI`` set it fails instead (CI always
    has ``../shared``: a missing copy there must not pass as a skip). A folder that is there but lacks the
    file is a broken copy: that fails too."""
    root = SHARED / rel.split("/")[0]
    if not root.is_dir():
        reason = f"../shared/data/{rel.split('/')[0]} not present beside the repository"
        if os.environ.get("CI"):
            pytest.fail(f"{reason} (CI is set: the shared data must be there)", pytrace=False)
        pytest.skip(reason)
    path = SHARED / rel
    if not path.exists():
        pytest.fail(f"../shared/data/{rel} missing (../shared/data/{rel.split('/')[0]} is there)", pytrace=False)
    return path


#: conftest fixtures that need FreeCAD: a test using one is marked ``freecad`` automatically (a test module names
#: its own such fixtures in ``FREECAD_FIXTURES``)
FREECAD_FIXTURES = ("part_shape", "doc", "nist_part")
_MODULE_MARK = re.compile(r"^pytestmark\s*=\s*\[?\s*pytest\.mark\.(freecad|gui)\b", re.M)


def needs_freecad_module(path) -> bool:
    """A test module marked ``freecad``/``gui`` as a whole (``pytestmark = pytest.mark.freecad``): read as text,
    so that with FreeCAD blocked it is not even imported (its module-level FreeCAD imports would fail)."""
    try:
        return bool(_MODULE_MARK.search(Path(path).read_text(encoding="utf-8")))
    except (OSError, UnicodeDecodeError):
        return False


def pytest_ignore_collect(collection_path, config):
    if BLOCKED and collection_path.suffix == ".py" and collection_path.name.startswith("test_"):
        return True if needs_freecad_module(collection_path) else None
    return None


@pytest.hookimpl(tryfirst=True)  # before ``-m`` deselects by marker
def pytest_collection_modifyitems(config, items):
    """Tests using a FreeCAD fixture are marked ``freecad``; with FreeCAD blocked the marked tests are skipped."""
    for item in items:
        local = getattr(getattr(item, "module", None), "FREECAD_FIXTURES", ())  # a module's own FreeCAD fixtures
        if any(name in getattr(item, "fixturenames", ()) for name in FREECAD_FIXTURES + tuple(local)):
            item.add_marker(pytest.mark.freecad)
    if not BLOCKED:
        return
    skip = pytest.mark.skip(reason=f"{BLOCK_ENV} is set: FreeCAD is blocked")
    for item in items:
        if item.get_closest_marker("freecad") or item.get_closest_marker("gui"):
            item.add_marker(skip)


def _shell_readers() -> tuple:
    """(nominal.readers registry, cadguard shell readers) entries registered by the FreeCAD shell."""
    from freecad_voxinspect.common import cadguard
    from freecad_voxinspect.nominal import readers

    shell = {kind: {k: r for k, r in table.items() if r.provider != readers.__name__}
             for kind, table in readers._REGISTRY.items()}
    return shell, dict(cadguard._EXTERNAL)


@pytest.fixture(autouse=True)
def _readers_by_marker(request):
    """A ``freecad``/``gui`` test gets the FreeCAD shell's CAD readers registered (as the CLI and the workbench
    do); a core test runs with the core's readers only (what the shell registered earlier is taken away for it,
    and put back after)."""
    from freecad_voxinspect.common import cadguard
    from freecad_voxinspect.nominal import readers

    if request.node.get_closest_marker("freecad") or request.node.get_closest_marker("gui"):
        from freecad_voxinspect.workbench.app import register_readers

        register_readers()
        yield
        return
    shell, external = _shell_readers()
    for kind, table in shell.items():
        for key in table:
            readers._REGISTRY[kind].pop(key, None)
    cadguard._EXTERNAL.clear()
    # no entry-point plugins either (with FreeCAD blocked they are tried: they must then register nothing)
    enabled = readers._plugins["enabled"]
    readers._plugins["enabled"] = BLOCKED
    try:
        yield
    finally:
        readers._plugins["enabled"] = enabled
        for kind, table in shell.items():
            readers._REGISTRY[kind].update(table)
        cadguard._EXTERNAL.update(external)


@pytest.fixture(scope="session")
def part_shape():
    """Factory ``part_shape(name) -> (Part.Shape, truth dict)`` for the builtin parts, cached per name."""
    from freecad_voxinspect.workbench.app.parts import build_part

    cache: dict = {}

    def get(name: str):
        if name not in cache:
            cache[name] = build_part(name)
        return cache[name]

    return get


@pytest.fixture(scope="session")
def part_nominal():
    """Factory ``part_nominal(name, deflection=0.02) -> Nominal`` for the builtin parts, cached: from the ``.npz``
    fixture at the fixtures' deflection (no FreeCAD), else converted from the FreeCAD solid."""
    from freecad_voxinspect.nominal.npz import load_nominal

    cache: dict = {}

    def get(name: str, deflection: float = FIXTURE_DEFLECTION):
        fixture = fixtures_match_this_freecad()
        key = (name, deflection, fixture)
        if key not in cache:
            npz = NOMINALS / f"{name}.npz"
            if deflection == FIXTURE_DEFLECTION and npz.is_file() and fixture:
                cache[key] = load_nominal(npz)
            else:
                # another deflection: converted from the FreeCAD solid (not the part_shape fixture, so that a test
                # using part_nominal is not marked freecad for it)
                from freecad_voxinspect.workbench.app.parts import build_part
                from freecad_voxinspect.workbench.app.shapes import nominal_from_shape

                cache[key] = nominal_from_shape(build_part(name)[0], name=name, deflection=deflection)
        return cache[key]

    return get


@pytest.fixture(scope="session")
def part_scan(part_nominal):
    """Factory ``part_scan(name, **virtual_scan_kwargs) -> VirtualScan``, cached per (name, arguments)."""
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    cache: dict = {}

    def freeze(v):
        if hasattr(v, "tolist"):
            v = v.tolist()
        if isinstance(v, (list, tuple)):
            return tuple(freeze(x) for x in v)
        return v

    def get(name: str, **kw):
        kw.setdefault("spacing", 0.05)
        kw.setdefault("sigma", 0.004)
        kw.setdefault("outlier_fraction", 0.0015)
        kw.setdefault("misalign", True)
        kw.setdefault("seed", 0)
        key = (name, tuple(sorted((k, freeze(v)) for k, v in kw.items())))
        if key not in cache:
            cache[key] = virtual_scan(part_nominal(name), **kw)
        return cache[key]

    return get


@pytest.fixture(scope="session")
def nist_part():
    """Factory ``nist_part(path) -> (Nominal, Plan)``: a STEP AP242 file's nominal (FreeCAD's reader) and its semantic
    PMI, read once per session (1–9 s a NIST part; several test modules inspect the same ones). Shared objects:
    copy arrays before changing them, ``dataclasses.replace`` a plan."""
    from freecad_voxinspect.plan.ap242 import read_ap242
    from freecad_voxinspect.workbench.app.shapes import load_nominal

    cache: dict = {}

    def get(path):
        key = str(Path(path).resolve())
        if key not in cache:
            cache[key] = (load_nominal(Path(path)), read_ap242(Path(path)))
        return cache[key]

    return get


@pytest.fixture
def doc():
    """A new FreeCAD document with Undo recording on, closed after the test (if the test did not close it)."""
    from freecad_voxinspect.workbench.app import import_freecad

    FreeCAD = import_freecad()
    d = FreeCAD.newDocument("VxTest")
    d.UndoMode = 1
    name = d.Name
    yield d
    if name in FreeCAD.listDocuments():
        FreeCAD.closeDocument(name)
