"""The layering of the package (issue #14), checked on the source and in fresh processes:

(a) every core module — everything outside ``workbench/`` and ``freecad/`` — imports with FreeCAD, FreeCADGui,
    Part and PySide blocked (``sys.modules[name] = None``), and no core module imports the shell, not even inside
    a function (the entry layers ``cli/`` and ``demo`` may: they load the shell's CAD readers);
(b) no import cycle among the package's modules (static graph of every import, function-level ones included;
    ``if TYPE_CHECKING:`` blocks excluded); the strongly connected components are named when there are any;
(c) ``workbench/app`` never imports ``workbench/gui`` or Qt;
(d) the core test modules (not marked ``freecad``/``gui``) import nothing from the shell or FreeCAD at module
    level, and a part of them passes in a subprocess with FreeCAD blocked (conftest's ``VOXINSPECT_BLOCK_FREECAD``).
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import BLOCK_ENV, BLOCKED_MODULES, needs_freecad_module

REPO = Path(__file__).resolve().parents[1]
PKG = REPO / "freecad_voxinspect"
NAME = "freecad_voxinspect"
SHELL = (f"{NAME}.workbench", f"{NAME}.freecad")
#: entry layers: they may import the shell (at call time) to register its readers
ENTRY = (f"{NAME}.cli", f"{NAME}.demo")
QT = ("PySide", "PySide2", "PySide6", "PyQt5", "PyQt6", "shiboken2", "shiboken6")
#: the one app module allowed Qt, and only QtCore inside a function: TechDraw 1.x delivers its projections through
#: Qt's event loop, so the headless drawing pumps it (no widget, no gui module)
QT_CORE_ALLOWED = {f"{NAME}.workbench.app.drawing"}


def module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def package_modules() -> dict:
    """{module name: path} of every module of the package."""
    return {module_name(p): p for p in sorted(PKG.rglob("*.py")) if "__pycache__" not in p.parts}


def is_core(name: str) -> bool:
    return not name.startswith(SHELL)


def _type_checking(node) -> bool:
    test = getattr(node, "test", None)
    return isinstance(node, ast.If) and (
        (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
        or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def imports_of(path: Path, name: str, modules=None, with_level: bool = False) -> list:
    """[(imported dotted name, line)] of every import statement in ``path`` (any depth; not TYPE_CHECKING).
    ``from a import b`` gives ``a.b`` when that is one of ``modules`` (a submodule), else ``a``. ``with_level``:
    (name, line, at_import_time) — False for an import inside a function (runs at call time)."""
    modules = package_modules() if modules is None else modules
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []

    def visit(node, top=True):
        if _type_checking(node):
            return
        if isinstance(node, ast.Import):
            out.extend((a.name, node.lineno, top) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:
                sub = f"{mod}.{a.name}"
                out.append((sub if sub in modules else mod, node.lineno, top))
        inner = top and not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        for child in ast.iter_child_nodes(node):
            visit(child, inner)

    visit(tree)
    return out if with_level else [(t, line) for t, line, _ in out]


def import_graph() -> dict:
    """{module: {imported package module: first line}}. Left out: a package's ``__init__`` importing one of its
    own submodules inside a function (e.g. a lookup table of kernels): Python has always initialised the package
    before any of its submodules, so that call-time import cannot take part in an initialisation cycle. Every other
    import counts, function-level ones included."""
    mods = package_modules()
    graph = {}
    for name, path in mods.items():
        edges = {}
        for target, line, at_import in imports_of(path, name, mods, with_level=True):
            if target not in mods or target == name:
                continue
            if path.name == "__init__.py" and target.startswith(name + ".") and not at_import:
                continue
            edges.setdefault(target, line)
        graph[name] = edges
    return graph


def strongly_connected(graph: dict) -> list:
    """The strongly connected components with more than one module (Tarjan), each a sorted list."""
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = [0]
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def _short(name: str) -> str:
    return name[len(NAME) + 1:] if name.startswith(NAME + ".") else name


def _describe(comp: list, graph: dict) -> str:
    members = set(comp)
    edges = [f"{_short(a)} -> {_short(b)} (line {graph[a][b]})" for a in comp for b in sorted(graph[a])
             if b in members]
    return "{" + ", ".join(_short(m) for m in comp) + "}: " + "; ".join(edges)


# ------------------------------------------------------------------------------------------------ (a)
def test_every_core_module_imports_without_freecad():
    core = sorted(n for n in package_modules() if is_core(n) and not n.endswith("__main__"))
    code = (
        "import importlib, json, sys, traceback\n"
        f"for name in {list(BLOCKED_MODULES)!r}:\n"
        "    sys.modules[name] = None\n"
        "failed = {}\n"
        f"for name in {core!r}:\n"
        "    try:\n"
        "        importlib.import_module(name)\n"
        "    except BaseException as exc:\n"
        "        failed[name] = traceback.format_exception_only(type(exc), exc)[-1].strip()\n"
        f"shell = sorted(m for m in sys.modules if m.startswith({SHELL!r}))\n"
        "print(json.dumps({'failed': failed, 'shell': shell}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(core) > 80  # the whole core was tried
    assert res["failed"] == {}, "core modules that need FreeCAD/PySide to import:\n" + "\n".join(
        f"  {k}: {v}" for k, v in res["failed"].items())
    assert res["shell"] == [], f"importing the core imported the shell: {res['shell']}"


def test_no_core_module_imports_the_shell_even_at_call_time():
    bad = []
    for name, path in package_modules().items():
        if not is_core(name) or name.startswith(ENTRY):
            continue
        for target, line in imports_of(path, name):
            if target.startswith(SHELL) or target.split(".")[0] in ("FreeCADGui",) + QT:
                bad.append(f"{path.relative_to(REPO)}:{line} imports {target}")
    assert not bad, "the core imports the shell / the GUI:\n" + "\n".join(sorted(set(bad)))


# ------------------------------------------------------------------------------------------------ (b)
def _cycles():
    graph = import_graph()
    return graph, strongly_connected(graph)


def test_no_import_cycle_in_the_core():
    graph, comps = _cycles()
    core = [c for c in comps if all(is_core(m) for m in c)]
    mixed = [c for c in comps if any(is_core(m) for m in c) and not all(is_core(m) for m in c)]
    assert not core and not mixed, "import cycles:\n" + "\n".join(_describe(c, graph) for c in core + mixed)


def test_no_import_cycle_in_the_workbench():
    graph, comps = _cycles()
    shell = [c for c in comps if not any(is_core(m) for m in c)]
    assert not shell, "workbench import cycles:\n" + "\n".join(_describe(c, graph) for c in shell)


def test_the_cycle_finder_finds_a_cycle():
    assert strongly_connected({"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}, "d": {"a": 1}}) == [["a", "b", "c"]]
    assert strongly_connected({"a": {"b": 1}, "b": {}}) == []


# ------------------------------------------------------------------------------------------------ (c)
def _app_gui_imports(at_import: bool) -> list:
    bad = []
    for name, path in package_modules().items():
        if not name.startswith(f"{NAME}.workbench.app"):
            continue
        for target, line, top in imports_of(path, name, with_level=True):
            qt = target.split(".")[0] in QT and not (not top and name in QT_CORE_ALLOWED)
            if top == at_import and (target.startswith(f"{NAME}.workbench.gui") or qt):
                bad.append(f"{path.relative_to(REPO)}:{line} imports {target}")
    return sorted(set(bad))


def test_workbench_app_never_imports_gui_or_qt_at_import_time():
    bad = _app_gui_imports(at_import=True)
    assert not bad, "workbench/app imports gui / Qt when imported:\n" + "\n".join(bad)


def test_workbench_app_never_imports_gui_or_qt_even_at_call_time():
    bad = _app_gui_imports(at_import=False)
    assert not bad, "workbench/app imports gui / Qt inside functions:\n" + "\n".join(bad)


# ------------------------------------------------------------------------------------------------ (d)
def core_test_modules() -> list:
    return sorted(p for p in (REPO / "tests").glob("test_*.py") if not needs_freecad_module(p))


def test_core_test_modules_import_nothing_from_the_shell_at_module_level():
    bad = []
    for path in core_test_modules():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:  # module level only: a test marked freecad may import the shell in its body
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                for n in names:
                    if n.startswith(SHELL) or n.split(".")[0] in ("FreeCAD", "FreeCADGui", "Part") + QT:
                        bad.append(f"{path.name}:{node.lineno} imports {n}")
    assert not bad, "\n".join(bad)
    assert len(core_test_modules()) >= 30


#: a quick part of the core suite (plan, sampling of the .npz nominals, protocol, readers), run with FreeCAD blocked
BLOCKED_SUBSET = ("test_readers.py", "test_plan_model.py", "test_sampling.py", "test_protocol.py",
                  "test_scanplan_layout.py")


def test_core_tests_pass_with_freecad_blocked(tmp_path):
    env = dict(os.environ, **{BLOCK_ENV: "1"})
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs",
           *[str(REPO / "tests" / m) for m in BLOCKED_SUBSET]]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=REPO, env=env)
    tail = out.stdout[-4000:] + out.stderr[-2000:]
    assert out.returncode == 0, tail
    assert " passed" in out.stdout and " failed" not in out.stdout, tail
    # the FreeCAD tests among them were skipped for the block, not run
    assert "FreeCAD is blocked" in out.stdout, tail


def test_blocked_mode_really_blocks_freecad():
    """The switch itself: with it FreeCAD, Part and PySide cannot be imported, without it FreeCAD and Part can
    (so the subset above proves something)."""
    code = ("import importlib.util, sys\n"
            f"spec = importlib.util.spec_from_file_location('vx_conftest', {str(REPO / 'tests' / 'conftest.py')!r})\n"
            "spec.loader.exec_module(importlib.util.module_from_spec(spec))\n"
            "from freecad_voxinspect.workbench.app import import_freecad\n"
            "failed = []\n"
            "try:\n"
            "    import_freecad()\n"
            "except Exception:\n"
            "    failed.append('FreeCAD')\n"
            "for name in ('Part', 'PySide'):\n"
            "    try:\n"
            "        __import__(name)\n"
            "    except ImportError:\n"
            "        failed.append(name)\n"
            "print(','.join(failed))\n")

    def run(blocked: bool) -> str:
        env = dict(os.environ)
        env.pop(BLOCK_ENV, None)
        if blocked:
            env[BLOCK_ENV] = "1"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO,
                             env=env)
        assert out.returncode == 0, out.stderr[-2000:]
        return out.stdout.strip()

    assert run(True) == "FreeCAD,Part,PySide"
    assert not run(False).startswith("FreeCAD") and "Part" not in run(False)
