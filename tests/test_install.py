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
from freecad_voxinspect.errors import VoxInspectError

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
