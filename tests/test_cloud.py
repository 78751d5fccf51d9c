"""Point cloud files in and out, and the clear errors for bad ones."""

import numpy as np
import pytest

from freecad_voxinspect.cli import main
from freecad_voxinspect.cloud.io import read_cloud, write_cloud
from freecad_voxinspect.common.errors import InputError

RNG = np.random.default_rng(0)
CLOUD = RNG.normal(size=(500, 3)) * [10, 5, 2]


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz", ".asc", ".pts"])
def test_round_trip(tmp_path, suffix):
    path = write_cloud(tmp_path / f"c{suffix}", CLOUD)
    back = read_cloud(path)
    assert back.shape == CLOUD.shape
    assert np.allclose(back, CLOUD, atol=1e-5)


def _ply(path, fmt, dtype, points, declared=None, extra_props=""):
    count = len(points) if declared is None else declared
    kind = "double" if dtype == "f8" else "float"
    head = (f"ply\nformat {fmt} 1.0\ncomment test\nelement vertex {count}\nproperty {kind} x\n"
            f"property {kind} y\nproperty {kind} z\n{extra_props}end_header\n")
    with open(path, "wb") as fh:
        fh.write(head.encode())
        if fmt == "ascii":
            fh.write("\n".join(" ".join(f"{v:.6f}" for v in p) for p in points).encode() + b"\n")
        else:
            order = "<" if fmt == "binary_little_endian" else ">"
            fh.write(points.astype(order + dtype).tobytes())
    return path


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("dtype", ["f4", "f8"])
def test_ply_variants(tmp_path, fmt, dtype):
    path = _ply(tmp_path / "c.ply", fmt, dtype, CLOUD)
    assert np.allclose(read_cloud(path), CLOUD, atol=1e-4)


def test_ply_header_that_lies_about_its_size(tmp_path):
    path = _ply(tmp_path / "lie.ply", "binary_little_endian", "f4", CLOUD, declared=900)
    with pytest.raises(InputError, match=r"lie\.ply.*900 vertices"):
        read_cloud(path)
    path = _ply(tmp_path / "lie2.ply", "ascii", "f4", CLOUD, declared=900)
    with pytest.raises(InputError, match=r"lie2\.ply.*900 vertices"):
        read_cloud(path)


def test_nan_rows_are_dropped(tmp_path, caplog):
    pts = CLOUD.copy()
    pts[[3, 7, 11]] = np.nan
    pts[20, 1] = np.inf
    path = write_cloud(tmp_path / "nan.ply", pts)
    with caplog.at_level("WARNING"):
        back = read_cloud(path)
    assert len(back) == len(CLOUD) - 4
    assert "dropped 4 row" in caplog.text


@pytest.mark.parametrize("content,message", [
    ("", "no point rows"),
    ("1 2 3\n1 2 3\n1 2 3\n1 2 3\n1 2 3\n", "all points are equal"),
    ("\n".join(f"{x} {y} 0" for x in range(5) for y in range(5)), "flat"),
    ("1 2 3\n4 5 6\n7 x 9\n1 1 1\n2 2 5\n", "line 3"),
])
def test_bad_text_clouds(tmp_path, content, message):
    path = tmp_path / "bad.xyz"
    path.write_text(content)
    with pytest.raises(InputError, match=message) as err:
        read_cloud(path)
    assert "bad.xyz" in str(err.value)


def test_missing_and_unknown_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_cloud(tmp_path / "nope.ply")
    (tmp_path / "c.dxf").write_text("v 1 2 3\n")
    with pytest.raises(InputError, match="unknown point cloud type"):
        read_cloud(tmp_path / "c.dxf")
    (tmp_path / "x.ply").write_text("hello\n")
    with pytest.raises(InputError, match="not a PLY file"):
        read_cloud(tmp_path / "x.ply")


def test_cli_reports_bad_input_without_traceback(tmp_path, capsys):
    (tmp_path / "empty.ply").write_bytes(b"")
    code = main(["segment", str(tmp_path / "empty.ply"), "--out", str(tmp_path / "s.json"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert "empty.ply" in err and "Traceback" not in err


def test_e57_in_metres_reads_as_millimetres(tmp_path):
    import pye57

    path = tmp_path / "scan.e57"
    e57 = pye57.E57(str(path), mode="w")
    e57.write_scan_raw({"cartesianX": CLOUD[:, 0] / 1000, "cartesianY": CLOUD[:, 1] / 1000,
                        "cartesianZ": CLOUD[:, 2] / 1000})
    e57.close()
    assert np.allclose(read_cloud(path), CLOUD, atol=1e-3)
    (tmp_path / "bad.e57").write_bytes(b"not an e57 file at all" * 100)
    with pytest.raises(InputError, match="bad.e57"):
        read_cloud(tmp_path / "bad.e57")


# ------------------------------------------------------------------- issue 16: lying headers, locales, blobs
@pytest.mark.parametrize("prop, words", [
    ("property\n", "bad property line 'property'"),
    ("property float\n", "bad property line 'property float'"),
    ("property list uchar z\n", "bad list property"),
    ("property list uchar wobble z\n", "unknown PLY property type 'wobble'"),
    ("property float z extra\n", "bad property line"),
])
def test_malformed_ply_property_lines_name_the_line(tmp_path, prop, words):
    path = tmp_path / "p.ply"
    head = f"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n{prop}end_header\n1 2 3\n"
    path.write_text(head)
    with pytest.raises(InputError) as err:
        read_cloud(path)
    assert "p.ply, line 6" in str(err.value) and words in str(err.value)


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_header_declaring_fewer_vertices_than_the_body_holds_is_refused(tmp_path, fmt):
    path = _ply(tmp_path / "short.ply", fmt, "f4", CLOUD, declared=len(CLOUD) - 1)
    with pytest.raises(InputError, match=rf"short\.ply.*declares {len(CLOUD) - 1} vertices.*lying header"):
        read_cloud(path)


def _mesh_ply(path, points, faces, declared_faces=None, tail=b""):
    """Binary PLY with a face element after the vertices (list uchar int vertex_indices)."""
    n = len(faces) if declared_faces is None else declared_faces
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {n}\nproperty list uchar int vertex_indices\n"
            "end_header\n").encode()
    body = b"".join(bytes([len(f)]) + np.asarray(f, "<i4").tobytes() for f in faces)
    path.write_bytes(head + points.astype("<f4").tobytes() + body + tail)
    return path


def test_ply_meshes_still_read_and_their_size_is_checked_too(tmp_path):
    tris = [(0, 1, 2)] * 50
    assert np.allclose(read_cloud(_mesh_ply(tmp_path / "tri.ply", CLOUD, tris)), CLOUD, atol=1e-4)
    mixed = [(0, 1, 2), (0, 1, 2, 3), (4, 5, 6)] * 20  # rows of different length: the walk
    assert np.allclose(read_cloud(_mesh_ply(tmp_path / "mixed.ply", CLOUD, mixed)), CLOUD, atol=1e-4)
    assert len(read_cloud(_mesh_ply(tmp_path / "nl.ply", CLOUD, tris, tail=b"\n"))) == len(CLOUD)  # a stray newline
    with pytest.raises(InputError, match="lying header"):
        read_cloud(_mesh_ply(tmp_path / "more.ply", CLOUD, tris, tail=np.zeros(6, "<f4").tobytes()))
    with pytest.raises(InputError, match="lying header"):
        read_cloud(_mesh_ply(tmp_path / "morefaces.ply", CLOUD, mixed, declared_faces=len(mixed) - 2))
    ascii_mesh = tmp_path / "am.ply"
    ascii_mesh.write_text(f"ply\nformat ascii 1.0\nelement vertex {len(CLOUD)}\nproperty float x\nproperty float y\n"
                          "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
                          + "".join(" ".join(f"{v:.6f}" for v in p) + "\n" for p in CLOUD) + "3 0 1 2\n3 1 2 3\n")
    assert len(read_cloud(ascii_mesh)) == len(CLOUD)
    ascii_mesh.write_text(ascii_mesh.read_text() + "3 2 3 4\n")
    with pytest.raises(InputError, match=r"am\.ply.*1 more data line.*lying header"):
        read_cloud(ascii_mesh)


@pytest.mark.parametrize("sep", [";", "; ", " ", "\t"])
def test_decimal_commas_are_read_as_decimals(tmp_path, sep):
    """'1,5;2,25;3' was read as six columns of wrong points with exit 0; now the commas are decimals."""
    path = tmp_path / "dc.txt"
    path.write_text("X;Y;Z\n" * (sep.strip() == ";") + "".join(
        sep.join(f"{v:.6f}".replace(".", ",") for v in p) + "\n" for p in CLOUD))
    assert np.allclose(read_cloud(path), CLOUD, atol=1e-5)


@pytest.mark.parametrize("line", ["1,5,2.5 3,5", "1.5,2,5 3", "1,5;2.5;3,5,1", "1,2,3 4,5,6"])
def test_ambiguous_commas_are_refused_naming_the_line(tmp_path, line):
    path = tmp_path / "amb.xyz"
    path.write_text("# a comment\n" + "\n".join([line] * 10) + "\n")
    with pytest.raises(InputError, match=r"amb\.xyz, line 2: ambiguous numbers"):
        read_cloud(path)


def test_comma_separated_clouds_are_unchanged(tmp_path):
    for name, fmt in (("c.xyz", "{:.6f},{:.6f},{:.6f}"), ("cs.xyz", "{:.6f}, {:.6f}, {:.6f}"),
                      ("s.xyz", "{:.6f};{:.6f};{:.6f}"), ("i.xyz", "{:.0f},{:.0f},{:.0f}")):
        (tmp_path / name).write_text("".join(fmt.format(*p) + "\n" for p in CLOUD))
        assert np.allclose(read_cloud(tmp_path / name), CLOUD, atol=0.51 if name == "i.xyz" else 1e-5), name


def test_bad_e57_is_one_line_and_the_library_stays_quiet(tmp_path, capfd):
    path = tmp_path / "bad.e57"
    path.write_bytes(b"ASTM-E57 but not really" * 200)
    with pytest.raises(InputError) as err:
        read_cloud(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: unreadable E57 file (") and "\n" not in msg and len(msg) < 200
    out = capfd.readouterr()
    assert "e57 exception" not in out.err.lower() and "libE57" not in out.err


def test_a_blob_of_almost_equal_points_is_refused_before_segmentation(tmp_path):
    from freecad_voxinspect.common.errors import VoxInspectError
    from freecad_voxinspect.segment.pipeline import segment

    blob = 5.0 + np.random.default_rng(1).integers(0, 2, size=(2000, 3)) * 1e-9
    path = write_cloud(tmp_path / "blob.ply", blob)
    with pytest.raises(InputError, match=r"blob\.ply: the cloud spans 1e-09 mm: far too small"):
        read_cloud(path)
    with pytest.raises(VoxInspectError, match="the cloud spans 1e-09 mm"):
        segment(blob)
    assert len(read_cloud(write_cloud(tmp_path / "small.ply", CLOUD * 1e-3))) == len(CLOUD)  # ~50 µm: still a cloud
