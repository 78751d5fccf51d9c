"""Install the VoxInspect workbench for the current user (``make install-workbench``).

FreeCAD loads every folder in ``$HOME/.local/share/FreeCAD/Mod/``, so the repository is linked there as
``Mod/VoxInspect``. The ``freecad`` binary resets ``PYTHONPATH``, so a ``.pth`` file in the user site dir
(processed by FreeCAD's embedded Python) names the venv's site-packages and the repository root. Both steps
are idempotent; ``--home DIR`` installs into a scratch home (tests); ``--uninstall`` removes both.
"""

from __future__ import annotations

import argparse
import os
import sys
import sysconfig
from pathlib import Path

from freecad_voxinspect.common.errors import VoxInspectError

MOD_NAME = "VoxInspect"
PTH_NAME = "voxinspect_venv.pth"
REPO_ROOT = Path(__file__).resolve().parents[1]


def mod_dir(home: Path) -> Path:
    """FreeCAD's user Mod folder entry for the workbench (``FreeCAD.getUserAppDataDir()`` + ``Mod``)."""
    return Path(home) / ".local" / "share" / "FreeCAD" / "Mod" / MOD_NAME


def pth_path(home: Path, version: tuple = sys.version_info[:2]) -> Path:
    """The ``.pth`` file in the user site dir of Python ``version`` (FreeCAD's Python is Debian's)."""
    return Path(home) / ".local" / "lib" / f"python{version[0]}.{version[1]}" / "site-packages" / PTH_NAME


def pth_lines(repo: Path = REPO_ROOT) -> list:
    """The paths FreeCAD's Python must see: this interpreter's (venv) site-packages, then the repository."""
    lines = []
    if sys.prefix != sys.base_prefix:  # running inside a venv
        for key in ("purelib", "platlib"):
            p = sysconfig.get_paths()[key]
            if p not in lines:
                lines.append(p)
    lines.append(str(Path(repo).resolve()))
    return lines


def install(home: Path | None = None, repo: Path = REPO_ROOT) -> tuple:
    """Link ``repo`` into the Mod folder and write the ``.pth``; returns (link, pth). Idempotent."""
    home = Path(home if home is not None else Path.home())
    link, pth = mod_dir(home), pth_path(home)
    repo = Path(repo).resolve()
    link.parent.mkdir(parents=True, exist_ok=True)
    if link.is_symlink():
        if Path(os.readlink(link)) != repo:
            link.unlink()
    elif link.exists():
        raise VoxInspectError(f"{link} exists and is not a link: remove it (an older copy of the workbench?)")
    if not link.is_symlink():
        link.symlink_to(repo, target_is_directory=True)
    pth.parent.mkdir(parents=True, exist_ok=True)
    text = "".join(f"{line}\n" for line in pth_lines(repo))
    if not pth.exists() or pth.read_text() != text:
        pth.write_text(text)
    return link, pth


def uninstall(home: Path | None = None) -> None:
    """Remove the Mod link and the ``.pth`` (only what :func:`install` created)."""
    home = Path(home if home is not None else Path.home())
    link, pth = mod_dir(home), pth_path(home)
    if link.is_symlink():
        link.unlink()
    if pth.exists():
        pth.unlink()


def main(argv: list | None = None) -> int:
    """Command line: ``python -m freecad_voxinspect.install [--home DIR] [--uninstall]``."""
    parser = argparse.ArgumentParser(prog="python -m freecad_voxinspect.install", description=__doc__.splitlines()[0])
    parser.add_argument("--home", type=Path, default=None, help="home folder to install into (default: $HOME)")
    parser.add_argument("--uninstall", action="store_true", help="remove the link and the .pth")
    args = parser.parse_args(argv)
    try:
        if args.uninstall:
            uninstall(args.home)
            print("VoxInspect workbench uninstalled")
            return 0
        link, pth = install(args.home)
    except (VoxInspectError, OSError) as exc:
        print(f"install: error: {exc}", file=sys.stderr)
        return 2
    print(f"VoxInspect workbench: {link} -> {REPO_ROOT}\npython paths for FreeCAD: {pth}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
