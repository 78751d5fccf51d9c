"""Shared fixtures: the thesis' case-study parts as nominal models and virtual scans, cached for the session.

``part_nominal("latching_lever")`` builds the FreeCAD solid once; ``part_scan("latching_lever", sigma=0.004)``
scans it once per distinct argument set (defaults: σ = 4 µm, 0.15 % outliers, random pose, seed 0).
Fixtures hand out the cached objects: they are frozen dataclasses, but their arrays are shared — copy before
modifying them in a test.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# Property tests draw the same examples on every run (determinism; CI never meets a new random case).
settings.register_profile("voxinspect", derandomize=True, database=None)
settings.load_profile("voxinspect")

REPO = Path(__file__).resolve().parents[1]


#: the small public-domain / Boost-licensed test data in the repository (see each folder's SOURCE.md)
TEST_DATA = REPO / "tests" / "data"
NIST = TEST_DATA / "nist-pmi"          # NIST MBE PMI AP242 files (public domain)
QIF_SAMPLES = TEST_DATA / "qif-community"  # QIF 3.0 sample documents (Boost licence)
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
def part_nominal(part_shape):
    """Factory ``part_nominal(name, deflection=0.02) -> Nominal`` for the builtin parts, cached."""
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape

    cache: dict = {}

    def get(name: str, deflection: float = 0.02):
        key = (name, deflection)
        if key not in cache:
            cache[key] = nominal_from_shape(part_shape(name)[0], name=name, deflection=deflection)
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
