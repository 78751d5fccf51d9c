"""A :class:`~freecad_voxinspect.nominal.faces.Nominal` saved with numpy (``.npz``): a CAD model the core reads
without FreeCAD.

Design: every array is stored as it is (float64 / int64, so a loaded nominal gives the same numbers to the last
bit as the one converted from the CAD), the rest (names, kinds, areas, neighbours, scalar surface parameters) as
one JSON text in the ``meta`` entry. Nothing is pickled (``allow_pickle=False``): an ``.npz`` from elsewhere
cannot run code. ``voxinspect`` reads ``.npz`` wherever it takes a CAD file (``--cad part.npz``); the face
numbering is the one of the CAD it was made from (``Face1…FaceN``).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.nominal.faces import Nominal, NominalFace

FORMAT = "voxinspect-nominal"
VERSION = 1
SUFFIX = ".npz"


def save_nominal(nominal: Nominal, path) -> Path:
    """Write ``nominal`` to ``path`` (compressed ``.npz``); returns the path."""
    path = Path(path)
    arrays = {"center_of_mass": np.asarray(nominal.center_of_mass, dtype=float),
              "bbox": np.asarray(nominal.bbox, dtype=float)}
    faces = []
    for i, f in enumerate(nominal.faces):
        params = {}
        for key, value in f.params.items():
            if isinstance(value, np.ndarray):
                arrays[f"f{i}_p_{key}"] = value
                params[key] = {"array": f"f{i}_p_{key}"}
            elif isinstance(value, (bool, np.bool_)):
                params[key] = bool(value)
            else:
                params[key] = float(value)
        for name in ("bbox", "vertices", "triangles", "triangle_normals"):
            arrays[f"f{i}_{name}"] = np.asarray(getattr(f, name))
        faces.append({"name": f.name, "kind": f.kind, "area": float(f.area), "neighbours": list(f.neighbours),
                      "params": params})
    meta = {"format": FORMAT, "version": VERSION, "name": nominal.name, "volume": float(nominal.volume),
            "faces": faces}
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        np.savez_compressed(fh, meta=np.array(json.dumps(meta)), **arrays)
    return path


def _open(path):
    p = Path(path)
    if not p.exists():
        raise InputError("file not found", path=p)
    try:
        data = np.load(p, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise InputError(f"not a readable .npz file ({exc})", path=p) from None
    if not hasattr(data, "files") or "meta" not in data.files:
        raise InputError("not a voxinspect nominal (.npz without 'meta'; write one with nominal.npz.save_nominal)",
                         path=p)
    try:
        meta = json.loads(str(data["meta"]))
    except (ValueError, TypeError) as exc:
        raise InputError(f"the nominal's 'meta' entry is not JSON ({exc})", path=p) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise InputError("not a voxinspect nominal (.npz of another kind)", path=p)
    if meta.get("version") != VERSION:
        raise InputError(f"nominal format version {meta.get('version')!r} is not supported (this voxinspect reads "
                         f"version {VERSION})", path=p)
    return p, data, meta


def face_count(path) -> int:
    """Number of faces of the nominal in ``path`` (reads only the JSON part)."""
    _, data, meta = _open(path)
    data.close()
    return len(meta.get("faces", ()))


def load_nominal(path) -> Nominal:
    """The :class:`Nominal` saved in ``path``; InputError naming the file if it is not one."""
    p, data, meta = _open(path)
    try:
        faces = []
        for i, fm in enumerate(meta["faces"]):
            params = {k: (np.array(data[v["array"]]) if isinstance(v, dict) else v) for k, v in fm["params"].items()}
            faces.append(NominalFace(name=str(fm["name"]), kind=str(fm["kind"]), params=params,
                                     area=float(fm["area"]), bbox=np.array(data[f"f{i}_bbox"]),
                                     neighbours=tuple(str(n) for n in fm["neighbours"]),
                                     vertices=np.array(data[f"f{i}_vertices"]),
                                     triangles=np.array(data[f"f{i}_triangles"]),
                                     triangle_normals=np.array(data[f"f{i}_triangle_normals"])))
        return Nominal(name=str(meta["name"]), faces=tuple(faces), volume=float(meta["volume"]),
                       center_of_mass=np.array(data["center_of_mass"]), bbox=np.array(data["bbox"]))
    except (KeyError, TypeError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(f"damaged voxinspect nominal ({type(exc).__name__}: {exc})", path=p) from None
    finally:
        data.close()
