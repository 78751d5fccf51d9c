"""The workbench installer: link into FreeCAD's user Mod folder and the .pth for FreeCAD's Python, idempotent,
into a scratch home; uninstall removes exactly that."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from freecad_voxinspect import install
from freecad_voxinspect.common.errors import VoxInspectError

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)

REPO = Path(__file__).resolve().parents[1]


def test_install_links_repo_and_writes_pth(tmp_path):
    link, pth = install.install(tmp_path)
    assert link == tmp_path / ".local/share/FreeCAD/Mod/VoxInspect" and link.is_symlink()
    assert link.resolve() == REPO and (link / "InitGui.py").exists() and (link / "package.xml").exists()
    v = sys.version_info
    assert pth == tmp_path / f".local/lib/python{v[0]}.{v[1]}/site-packages/voxinspect_venv.pth"
    lines = pth.read_text().splitlines()
    assert lines[-1] == str(REPO)
    if sys.prefix != sys.base_prefix:
        assert sysconfig.get_paths()["purelib"] in lines
    stamp = pth.stat().st_mtime_ns
    assert install.install(tmp_path) == (link, pth) and pth.stat().st_mtime_ns == stamp  # idempotent
    install.uninstall(tmp_path)
    assert not link.exists() and not link.is_symlink() and not pth.exists()


def test_install_repairs_a_stale_link_and_refuses_a_real_folder(tmp_path):
    link = install.mod_dir(tmp_path)
    link.parent.mkdir(parents=True)
    link.symlink_to(tmp_path)
    install.install(tmp_path)
    assert link.resolve() == REPO
    link.unlink()
    link.mkdir()
    with pytest.raises(VoxInspectError, match="not a link"):
        install.install(tmp_path)


def test_command_line(tmp_path):
    run = subprocess.run([sys.executable, "-m", "freecad_voxinspect.install", "--home", str(tmp_path)],
                         capture_output=True, text=True, cwd=REPO, env={**os.environ})
    assert run.returncode == 0 and "VoxInspect" in run.stdout
    assert install.mod_dir(tmp_path).is_symlink()
    run = subprocess.run([sys.executable, "-m", "freecad_voxinspect.install", "--home", str(tmp_path), "--uninstall"],
                         capture_output=True, text=True, cwd=REPO)
    assert run.returncode == 0 and not install.mod_dir(tmp_path).is_symlink()


# ---- the Addon Manager's route: the repository cloned into Mod/, its Python packages from package.xml -------------

NS = {"p": "https://wiki.freecad.org/Package_Metadata"}
#: pip name → import name, where they differ (the Addon Manager imports the declared name to decide what is missing)
IMPORT_NAMES = {"pyserial": "serial", "cadquery-ocp-novtk": "OCP"}
#: declared for the Addon Manager → the distribution requirements.txt installs (open3d-cpu: Linux-only wheels)
REQUIREMENT_NAMES = {"open3d": "open3d-cpu"}
#: large binary wheels the test does not download again: the venv has them (checked), FreeCAD's import is not tested
HEAVY = {"open3d", "cadquery-ocp-novtk", "numpy", "scipy", "matplotlib", "lxml", "dask", "distributed", "pye57"}
TEST_ONLY = {"pytest", "pytest-timeout", "pytest-xdist", "hypothesis", "setuptools"}


def declared_python_packages() -> dict:
    """{pip name: optional} of package.xml's Python dependencies (top level and content items)."""
    import xml.etree.ElementTree as ET

    root = ET.parse(REPO / "package.xml").getroot()
    return {d.text.strip(): d.get("optional") == "true" for d in root.iter("{%s}depend" % NS["p"])
            if d.get("type") == "python"}


def requirement_names() -> set:
    import re

    names = set()
    for line in (REPO / "requirements.txt").read_text(encoding="utf-8").splitlines():
        line = line.split("#")[0].strip()
        if line:
            names.add(re.split(r"[ <>=~!;\[]", line, maxsplit=1)[0].lower())
    return names


def test_package_xml_for_the_addon_manager():
    from freecad_voxinspect.workbench.app import import_freecad

    FreeCAD = import_freecad()
    meta = FreeCAD.Metadata(str(REPO / "package.xml"))
    assert meta.Name == "VoxInspect" and meta.FreeCADMin == "0.20.0"
    (wb,) = meta.Content["workbench"]
    assert wb.Classname == "VoxInspectWorkbench" and (REPO / wb.Icon).is_file()
    macros = [f for m in meta.Content["macro"] for f in (m.File if isinstance(m.File, list) else [m.File])]
    assert macros and all((REPO / f).is_file() for f in macros)
    assert "class VoxInspectWorkbench" in (REPO / "freecad_voxinspect" / "workbench" / "gui" / "workbench.py").read_text()
    declared = declared_python_packages()
    assert {d["package"] for d in meta.Depend} == set(declared)  # what this FreeCAD's parser reads
    # the pip names, never the import names (PyPI's `serial` and `ocp` are other projects)
    assert not {"serial", "OCP", "ocp"} & set(declared)
    # exactly the runtime requirements of requirements.txt
    assert {REQUIREMENT_NAMES.get(n, n).lower() for n in declared} == requirement_names() - TEST_ONLY
    required = {n for n, opt in declared.items() if not opt}
    assert {"numpy", "scipy", "open3d", "cadquery-ocp-novtk", "lxml"} <= required


def _freecadcmd(home: Path, script: str, tmp: Path) -> dict:
    """Run ``script`` in freecadcmd as a user whose home is ``home`` (FreeCAD's own Python, no venv, no
    PYTHONPATH); the script prints one line 'VXJSON:' + json."""
    import json

    path = tmp / "vx_check.py"
    path.write_text(script, encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["HOME"] = str(home)
    proc = subprocess.run(["freecadcmd", str(path)], env=env, cwd=tmp, capture_output=True, text=True, timeout=300)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("VXJSON:")]
    assert lines, f"rc {proc.returncode}: {proc.stdout[-2000:]} {proc.stderr[-2000:]}"
    return json.loads(lines[-1][len("VXJSON:"):])


def test_addon_manager_route_clone_into_mod_and_pip_target(tmp_path):
    """As the Addon Manager installs it: the repository copied into the user's Mod folder (not a link), the
    missing Python packages (``__import__`` of the declared name fails in FreeCAD's Python) installed with
    ``python3 -m pip install --target`` into the AdditionalPythonPackages folder that FreeCAD puts on sys.path
    (FreeCAD 0.20: that folder; 1.x: its py3XX subfolder); then FreeCAD loads the workbench's Init.py from there
    and finds the package and those packages."""
    import importlib.metadata
    import shutil

    home = tmp_path / "home"
    data = home / ".local" / "share" / "FreeCAD"
    mod = data / "Mod" / "VoxInspect"
    shutil.copytree(REPO, mod, ignore=shutil.ignore_patterns(".venv", ".git", "artifacts", "__pycache__", "demo-out",
                                                               "*.egg-info", ".hypothesis", "bench"))
    declared = declared_python_packages()
    probe = _freecadcmd(home, (
        "import json, sys, FreeCAD\n"
        f"names = {sorted(declared)!r}\n"
        f"imports = {IMPORT_NAMES!r}\n"
        "missing = []\n"
        "for n in names:\n"
        "    try:\n"
        "        __import__(n)\n"  # the Addon Manager's own check, on the declared name
        "    except ImportError:\n"
        "        missing.append(n)\n"
        "print('VXJSON:' + json.dumps({'version': [int(x) for x in FreeCAD.Version()[:2]],\n"
        "      'python': list(sys.version_info[:2]), 'missing': missing}))\n"), tmp_path)
    py = probe["python"]
    target = data / "AdditionalPythonPackages"
    if tuple(probe["version"]) >= (0, 21):
        target = target / f"py{py[0]}{py[1]}"
    target.mkdir(parents=True)
    light = [n for n in probe["missing"] if n not in HEAVY]
    assert {"pyserial", "cadquery-ocp-novtk"} <= set(probe["missing"])  # their import names differ: always "missing"
    assert light, "nothing left to install the Addon Manager's way"
    pip = subprocess.run(["/usr/bin/python3", "-m", "pip", "install", "--disable-pip-version-check", "-q",
                          "--target", str(target), *light], capture_output=True, text=True, timeout=600)
    assert pip.returncode == 0, pip.stderr[-3000:]
    for name in set(probe["missing"]) & HEAVY:  # not downloaded here: the venv (make setup) has them
        assert importlib.metadata.distribution(REQUIREMENT_NAMES.get(name, name))
    seen = _freecadcmd(home, (
        "import json, sys, FreeCAD\n"
        "import freecad_voxinspect\n"
        f"imports = {{n: {IMPORT_NAMES!r}.get(n, n) for n in {light!r}}}\n"
        "where = {n: __import__(m).__file__ for n, m in imports.items()}\n"
        "print('VXJSON:' + json.dumps({'package': freecad_voxinspect.__file__, 'where': where,\n"
        "      'e57': FreeCAD.getImportType('e57'), 'path': [p for p in sys.path if 'Additional' in p]}))\n"),
        tmp_path)
    assert Path(seen["package"]).resolve().is_relative_to(mod.resolve())  # the clone in Mod/, not the repository
    assert str(target) in seen["path"]
    assert all(Path(f).resolve().is_relative_to(target.resolve()) for f in seen["where"].values()), seen["where"]
    assert "freecad_voxinspect.workbench.app.importer" in str(seen["e57"])  # the workbench's Init.py ran from Mod/
