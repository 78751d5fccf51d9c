"""Point clouds in and out: PLY (ascii/binary, float/double), PCD, XYZ/ASC/PTS/TXT text, E57. Units are mm.

Our own PLY and text readers (numpy, no per-point Python loop) check what the file claims against what it holds,
so a lying header or a bad line is reported with the file and line instead of a silent truncation. Rows with
NaN/inf are dropped and counted in the log; empty, flat (rank < 3), blob-sized (< 1 µm) or unreadable clouds
are errors. A PLY body holding more than its header declares is refused as well (a lying header). Text clouds may
use decimal commas (``1,5;2,25;3`` or ``1,5 2,25 3``); commas both inside and between fields are refused as
ambiguous.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import sys
from pathlib import Path

import numpy as np

from freecad_voxinspect.common.arrays import bounds, finite_rows
from freecad_voxinspect.common.errors import InputError

log = logging.getLogger(__name__)

CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".asc", ".pts", ".txt", ".e57")
MIN_SPAN = 1e-3  # mm: a cloud spanning less than 1 µm is no part scan (a blob of coincident points)

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def read_cloud(path: str | os.PathLike, check: bool = True) -> np.ndarray:
    """Read a point cloud file into an (N, 3) float64 array in file order (NaN/inf rows dropped)."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", path)
    if path.is_dir():
        raise InputError("is a folder, not a point cloud file", path)
    suffix = path.suffix.lower()
    from freecad_voxinspect.cloud.mesh import MESH_SUFFIXES, read_mesh_points

    if suffix in MESH_SUFFIXES:  # STL/OBJ meshes: a surface sample (mesh.py); PLY meshes: their vertices
        points = read_mesh_points(path)
    elif suffix == ".ply":
        points = _read_ply(path)
    elif suffix == ".pcd":
        points = _read_pcd(path)
    elif suffix in (".xyz", ".asc", ".pts", ".txt"):
        points = _read_text(path)
    elif suffix == ".e57":
        points = _read_e57(path)
    else:
        raise InputError(f"unknown point cloud type '{suffix}' (use one of {', '.join(CLOUD_SUFFIXES)})", path)
    points = np.asarray(points, dtype=np.float64)
    finite = finite_rows(points)
    dropped = int(len(points) - finite.sum())
    if dropped:
        log.warning("%s: dropped %d row(s) with NaN/inf coordinates", path, dropped)
        points = points[finite]
    if check:
        check_cloud(points, path)
    return np.ascontiguousarray(points)


def check_cloud(points: np.ndarray, path: object = "cloud") -> None:
    """Raise InputError if the cloud is empty, has all points equal, or is flat (rank < 3)."""
    if len(points) == 0:
        raise InputError("the cloud is empty (no valid points)", path)
    if len(points) < 4:
        raise InputError(f"only {len(points)} point(s); a scan needs many more", path)
    lo, hi = bounds(points)
    extent = hi - lo
    if not np.any(extent > 0):
        raise InputError("all points are equal", path)
    span = float(np.max(extent))
    if span < MIN_SPAN:
        raise InputError(f"the cloud spans {span:.3g} mm: far too small for a part scan (a blob of almost "
                         f"coincident points, or not in mm?)", path)
    sample = points[:: max(1, len(points) // 20000)]
    centred = sample - sample.mean(axis=0)
    singular = np.linalg.svd(centred, compute_uv=False)
    scale = max(float(singular[0]), 1e-300)
    if singular[-1] / scale < 1e-6:
        kind = "on a single line" if singular[1] / scale < 1e-6 else "on a single plane (rank < 3)"
        raise InputError(f"the cloud is flat: all points lie {kind}; a part scan needs 3-D extent", path)


def _read_ply(path: Path) -> np.ndarray:
    with open(path, "rb") as fh:
        first = fh.readline()
        if first.strip() != b"ply":
            raise InputError("not a PLY file (first line is not 'ply')", path, line=1)
        fmt, elements, lineno = None, [], 1
        while True:
            raw = fh.readline()
            lineno += 1
            if not raw:
                raise InputError("PLY header has no 'end_header'", path, line=lineno)
            words = raw.decode("ascii", "replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "end_header":
                break
            if words[0] == "format":
                fmt = words[1] if len(words) > 1 else None
            elif words[0] == "element":
                if len(words) != 3 or not words[2].isdigit():
                    raise InputError(f"bad element line '{raw.decode(errors='replace').strip()}'", path, line=lineno)
                elements.append([words[1], int(words[2]), []])
            elif words[0] == "property":
                if not elements:
                    raise InputError("property before any element", path, line=lineno)
                text = raw.decode("ascii", "replace").strip()
                if len(words) >= 2 and words[1] == "list":
                    if len(words) != 5:
                        raise InputError(f"bad list property '{text}' (expected 'property list COUNTTYPE "
                                         f"ITEMTYPE NAME')", path, line=lineno)
                    for t in words[2:4]:
                        if t not in _PLY_TYPES:
                            raise InputError(f"unknown PLY property type '{t}'", path, line=lineno)
                    elements[-1][2].append((words[4], "list", _PLY_TYPES[words[2]], _PLY_TYPES[words[3]]))
                else:
                    if len(words) != 3:
                        raise InputError(f"bad property line '{text}' (expected 'property TYPE NAME')", path,
                                         line=lineno)
                    if words[1] not in _PLY_TYPES:
                        raise InputError(f"unknown PLY property type '{words[1]}'", path, line=lineno)
                    elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
        header_bytes = fh.tell()
        body = fh.read()
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"unknown PLY format '{fmt}'", path)
    vertex = next((e for e in elements if e[0] == "vertex"), None)
    if vertex is None:
        raise InputError("PLY file has no 'vertex' element", path)
    name, count, props = vertex
    names = [p[0] for p in props]
    for axis in "xyz":
        if axis not in names:
            raise InputError(f"PLY vertex element has no '{axis}' property", path)
    if any(p[1] == "list" for p in props):
        raise InputError("list properties in the vertex element are not supported", path)
    before = elements[: elements.index(vertex)]
    after = elements[elements.index(vertex) + 1:]
    if fmt == "ascii":
        return _ply_ascii_vertices(path, body, before, after, count, names, header_lines=lineno)
    if any(any(p[1] == "list" for p in e[2]) for e in before):
        raise InputError("list elements before the vertex element are not supported", path)
    order = "<" if fmt == "binary_little_endian" else ">"
    skip = sum(e[1] * int(np.dtype([(p[0], order + p[1]) for p in e[2]]).itemsize) for e in before)
    dtype = np.dtype([(p[0], order + p[1]) for p in props])
    need = skip + count * dtype.itemsize
    if len(body) < need:
        raise InputError(
            f"PLY header declares {count} vertices ({need} bytes of data) but the file holds only "
            f"{len(body)} bytes after the {header_bytes}-byte header (truncated or lying header)", path)
    end = skip + count * dtype.itemsize
    for e in after:
        size = _ply_element_bytes(body, end, e, order)
        if size is None:  # the later elements (faces, …) are cut short: the vertices are complete
            log.warning("%s: the PLY element '%s' after the vertices is truncated", path, e[0])
            end = len(body)
            break
        end += size
    extra = body[end:]
    if len(extra) >= dtype.itemsize or extra.strip(b" \t\r\n\0"):
        raise InputError(
            f"PLY header declares {count} vertices but the file holds {len(extra)} bytes more than its elements "
            f"need (about {len(extra) // dtype.itemsize} more vertices: lying header)", path)
    data = np.frombuffer(body, dtype=dtype, count=count, offset=skip)
    out = np.empty((count, 3), dtype=np.float64)  # one converting copy per column (no stacked temporary)
    for i, name in enumerate("xyz"):
        out[:, i] = data[name]
    return out


def _ply_element_bytes(body: bytes, offset: int, element: list, order: str) -> int | None:
    """Byte size of a binary PLY element starting at ``offset`` (None if the body ends before it does)."""
    _, n, props = element
    if not any(p[1] == "list" for p in props):
        size = n * np.dtype([(p[0], order + p[1]) for p in props]).itemsize
        return size if offset + size <= len(body) else None
    if n == 0:
        return 0
    # fast path: every row has the lists of the first row (e.g. all triangles); checked on a strided view
    layout: list = []
    if _ply_row_end(body, offset, props, order, layout) is None:
        return None
    row = np.dtype(layout)
    if offset + n * row.itemsize <= len(body):
        rows = np.frombuffer(body, row, n, offset)
        if all(np.all(rows[f"n_{p[0]}"] == rows[f"n_{p[0]}"][0]) for p in props if p[1] == "list"):
            return n * row.itemsize
    pos = offset  # rows of different lengths: walk them
    for _ in range(n):
        pos = _ply_row_end(body, pos, props, order)
        if pos is None or pos > len(body):
            return None
    return pos - offset


def _ply_row_end(body: bytes, pos: int, props: list, order: str, layout: list | None = None) -> int | None:
    """Offset just past one binary PLY row starting at ``pos`` (None if a list count lies beyond the body);
    with ``layout``, the row's numpy dtype fields (``n_NAME`` count + ``NAME`` items per list) are appended."""
    for p in props:
        if p[1] == "list":
            ct = np.dtype(order + p[2])
            if pos + ct.itemsize > len(body):
                return None
            k = int(np.frombuffer(body, ct, 1, pos)[0])
            if layout is not None:
                layout += [(f"n_{p[0]}", order + p[2]), (p[0], order + p[3], (k,))]
            pos += ct.itemsize + k * np.dtype(p[3]).itemsize
        else:
            if layout is not None:
                layout.append((p[0], order + p[1]))
            pos += np.dtype(p[1]).itemsize
    return pos


def _ply_ascii_vertices(path: Path, body: bytes, before: list, after: list, count: int, names: list,
                        header_lines: int):
    lines = body.split(b"\n")
    start = sum(e[1] for e in before)
    rows = lines[start:start + count]
    rows = [r for r in rows if r.strip()]
    if len(rows) < count:
        raise InputError(f"PLY header declares {count} vertices but the file holds only {len(rows)} "
                         f"vertex lines (truncated or lying header)", path)
    tail = lines[start + count:]
    declared_after = sum(e[1] for e in after)
    if not declared_after:
        extra = sum(1 for r in tail if r.strip()) if b"".join(tail).strip() else 0
    else:
        extra = sum(1 for r in tail if r.strip()) - declared_after
    if extra > 0:
        raise InputError(f"PLY header declares {count} vertices but the file holds {extra} more data line(s) "
                         f"than its elements need (lying header)", path, line=header_lines + start + count + 1)
    ncol = len(names)
    values = _parse_numbers(b" ".join(rows))
    if values.size != count * ncol:
        _raise_bad_line(path, rows, ncol, header_lines + start)
    table = values.reshape(count, ncol)
    return table[:, [names.index("x"), names.index("y"), names.index("z")]]


def _raise_bad_line(path: Path, rows: list, ncol: int, first_line_offset: int):
    for i, row in enumerate(rows):
        words = row.replace(b",", b" ").split()
        try:
            vals = [float(w) for w in words]
        except ValueError:
            raise InputError(f"not a number in '{row.decode(errors='replace').strip()[:60]}'",
                             path, line=first_line_offset + i + 1) from None
        if len(vals) < ncol:
            raise InputError(f"expected {ncol} values, found {len(vals)}", path, line=first_line_offset + i + 1)
    raise InputError("inconsistent number of values per line", path)


def _parse_numbers(text: bytes) -> np.ndarray:
    """All whitespace-separated numbers in ``text`` (stops at the first non-number; callers check the count)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return np.fromstring(text.decode("ascii", "replace"), sep=" ")


_COMMENT = re.compile(rb"^\s*(#|//|%|;)")
_DECIMAL_COMMA = re.compile(rb"[+-]?(?:\d+,\d*|,\d+)(?:[eE][+-]?\d+)?")  # 1,5  -0,25  1,5e-3
_PLAIN_NUMBER = re.compile(rb"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_INNER_COMMA = re.compile(rb"\d,\d")


def _decimal_commas(path: Path, lines: list, probe: int = 100) -> bool:
    """Whether the numbers of a text cloud use decimal commas (``1,5;2,25;3`` or ``1,5 2,25 3``), judged on the
    first data line with a comma inside a field. A comma is a field separator when the fields are not also
    separated by ``;`` or blanks (``1.5,2.5,3.5``, ``1, 2, 3``); a line mixing both ways is ambiguous: refused."""
    seen = 0
    for i, line in enumerate(lines):
        if not line.strip() or _COMMENT.match(line):
            continue
        seen += 1
        if seen > probe:
            break
        fields = [f.strip() for f in (line.split(b";") if b";" in line else line.split())]
        fields = [f for f in fields if f]
        if len(fields) < 2 or not any(_INNER_COMMA.search(f) for f in fields):
            continue
        if all(_DECIMAL_COMMA.fullmatch(f) or _PLAIN_NUMBER.fullmatch(f) and b"." not in f for f in fields):
            return True
        raise InputError(f"ambiguous numbers '{line.decode(errors='replace').strip()[:60]}': commas both "
                         f"inside and between the fields (decimal commas?); use '.' for decimals and blanks, "
                         f"',' or ';' between x y z", path, line=i + 1)
    return False


def _read_text(path: Path) -> np.ndarray:
    raw = path.read_bytes()
    if b"\0" in raw[:4096]:
        raise InputError("binary data in a text point file", path)
    raw = raw.replace(b"\r", b"")
    raw_lines = raw.split(b"\n")
    if _decimal_commas(path, raw_lines):
        raw = raw.replace(b",", b".")
    lines = raw.replace(b",", b" ").replace(b";", b" ").split(b"\n")
    keep = []
    first_data = None
    for i, line in enumerate(lines):
        if not line.strip() or _COMMENT.match(raw_lines[i]):
            continue
        if first_data is None:
            first_data = i
            words = line.split()
            if len(words) == 1 and path.suffix.lower() == ".pts":
                continue  # PTS files start with the point count
            try:
                [float(w) for w in words]
            except ValueError:
                continue  # a header line of column names
        keep.append(i)
    if not keep:
        raise InputError("no point rows found", path)
    ncol = len(lines[keep[0]].split())
    if ncol < 3:
        raise InputError(f"expected at least 3 columns (x y z), found {ncol}", path, line=keep[0] + 1)
    rows = [lines[i] for i in keep]
    values = _parse_numbers(b" ".join(rows))
    if values.size != len(rows) * ncol:
        for i in keep:
            words = lines[i].split()
            try:
                vals = [float(w) for w in words]
            except ValueError:
                raise InputError(f"not a number in '{lines[i].decode(errors='replace').strip()[:60]}'",
                                 path, line=i + 1) from None
            if len(vals) != ncol:
                raise InputError(f"expected {ncol} columns as on line {keep[0] + 1}, found {len(vals)}",
                                 path, line=i + 1)
        raise InputError("inconsistent number of columns", path)
    return values.reshape(len(rows), ncol)[:, :3]


def _read_pcd(path: Path) -> np.ndarray:
    import open3d as o3d

    head = path.read_bytes()[:2048]
    if b"DATA" not in head or b"POINTS" not in head:
        raise InputError("not a PCD file (no POINTS/DATA header)", path)
    pcd = o3d.io.read_point_cloud(str(path), format="pcd", remove_nan_points=False, remove_infinite_points=False)
    points = np.asarray(pcd.points, dtype=np.float64)
    declared = re.search(rb"POINTS\s+(\d+)", head)
    if declared and int(declared.group(1)) != len(points):
        raise InputError(f"PCD header declares {int(declared.group(1))} points but {len(points)} could be read "
                         f"(truncated or lying header)", path)
    return points


def _read_e57(path: Path) -> np.ndarray:
    try:
        import pye57
    except ImportError as exc:  # pragma: no cover - installed by make setup
        raise InputError("reading E57 needs pye57 (run `make setup`)", path) from exc
    try:
        with _quiet_stderr():  # libE57Format reports on stderr too
            e57 = pye57.E57(str(path))
            parts = []
            for i in range(e57.scan_count):
                data = e57.read_scan(i, ignore_missing_fields=True, transform=True)
                parts.append(np.column_stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]]))
    except Exception as exc:  # pye57 raises bare RuntimeErrors from libE57Format with a multi-line dump
        first = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), type(exc).__name__)
        first = first.lstrip("*").strip()
        if first.lower().startswith("got an e57 exception:"):
            first = first.split(":", 1)[1].strip()
        raise InputError(f"unreadable E57 file ({first.rstrip('(').strip()})", path) from None
    if not parts:
        raise InputError("the E57 file holds no scan", path)
    # E57 stores metres by convention; voxinspect works in mm.
    return np.vstack(parts) * 1000.0


@contextlib.contextmanager
def _quiet_stderr():
    """Send file descriptor 2 to /dev/null for the block (C libraries that print past Python's sys.stderr)."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def write_cloud(path: str | os.PathLike, points: np.ndarray, normals: np.ndarray | None = None) -> Path:
    """Write a cloud as binary double PLY, PCD, XYZ/ASC/PTS text (chosen by suffix); returns the path."""
    path = Path(path)
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be (N, 3), got {points.shape}", path)
    suffix = path.suffix.lower()
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".ply":
        cols = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
        if normals is not None:
            cols += [("nx", "<f8"), ("ny", "<f8"), ("nz", "<f8")]
        data = np.empty(len(points), dtype=cols)
        data["x"], data["y"], data["z"] = points.T
        if normals is not None:
            data["nx"], data["ny"], data["nz"] = np.asarray(normals, dtype=np.float64).T
        header = ["ply", "format binary_little_endian 1.0", "comment voxinspect, units mm",
                  f"element vertex {len(points)}"] + [f"property double {c[0]}" for c in cols] + ["end_header"]
        with open(path, "wb") as fh:
            fh.write(("\n".join(header) + "\n").encode("ascii"))
            fh.write(data.tobytes())
    elif suffix == ".pcd":
        import open3d as o3d

        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        if normals is not None:
            pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=np.float64))
        o3d.io.write_point_cloud(str(path), pcd, write_ascii=False)
    elif suffix in (".xyz", ".asc", ".pts", ".txt"):
        with open(path, "w") as fh:
            if suffix == ".pts":
                fh.write(f"{len(points)}\n")
            np.savetxt(fh, points, fmt="%.6f")
    else:
        raise InputError(f"cannot write point cloud type '{suffix}'", path)
    return path
