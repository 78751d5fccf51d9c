"""The workbench in the real FreeCAD GUI under Xvfb: installed into a scratch HOME with
``freecad_voxinspect.install --home``, driven by gui_flow.py through the whole flow; gui_flow writes what it saw
to a JSON file and the images to tests/artifacts/gui/ (screenshots of the 3D view, drawing pages as PNG)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import cases
import numpy as np
import pytest
from gui_harness import run_flow

from freecad_voxinspect.workbench.app import import_freecad

FreeCAD = import_freecad()
import Part  # noqa: E402,F401

from freecad_voxinspect.workbench.app import document, preferences  # noqa: E402

pytestmark = pytest.mark.gui  # needs the FreeCAD GUI (Xvfb)

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
ARTIFACTS = REPO / "tests" / "artifacts" / "gui"

def _headless_fcstd(path: Path) -> None:
    doc = FreeCAD.newDocument("HeadlessResults")
    plate = doc.addObject("Part::Feature", "Plate")
    plate.Shape = cases.pin_plate()
    doc.recompute()
    document.write_results(doc, plate, cases.synthetic_results(plate.Shape, scan="cavity_7.ply"))
    doc.saveAs(str(path))
    FreeCAD.closeDocument(doc.Name)


def _lever_inputs(tmp: Path) -> dict:
    from freecad_voxinspect.cloud.io import write_cloud
    from freecad_voxinspect.workbench.app.parts import build_part
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    shape = build_part("latching_lever")[0]
    scan = virtual_scan(nominal_from_shape(shape, "latching_lever"), spacing=0.2, sigma=0.004, seed=3)
    write_cloud(tmp / "lever_cavity_1.ply", scan.points)
    np.savetxt(tmp / "lever_metres.xyz", scan.points / 1000.0)
    (tmp / "lever_plan.json").write_text(json.dumps(cases.lever_plan(shape)))
    return {"scan": str(tmp / "lever_cavity_1.ply"), "scan_m": str(tmp / "lever_metres.xyz"),
            "plan": str(tmp / "lever_plan.json"), "n_points": len(scan.points)}


@pytest.fixture(scope="module")
def gui(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gui")
    _headless_fcstd(tmp / "headless.FCStd")
    lever = _lever_inputs(tmp)
    legacy = {}  # copies: opening never touches the committed files
    for key, name in (("legacy_fcstd", "legacy_results_plan.FCStd"),
                      ("legacy_gui_fcstd", "legacy_results_plan_gui.FCStd")):
        legacy[key] = str(tmp / name)
        (tmp / name).write_bytes((REPO / "tests" / "data" / "legacy" / name).read_bytes())
    out = run_flow("gui_flow.py", tmp, ARTIFACTS, 180, repo=str(REPO), headless_fcstd=str(tmp / "headless.FCStd"),
                   max_display=lever["n_points"] // 3, **lever, **legacy)
    for pdf in ARTIFACTS.glob("*.pdf"):
        subprocess.run(["pdftoppm", "-png", "-r", "60", "-singlefile", str(pdf), str(pdf.with_suffix(""))],
                       check=True, capture_output=True)
    return out


def _no_error(out, step):
    assert step not in out["errors"], out["errors"][step]
    assert step in out["steps"]


def _is_red(rgb):
    r, g, b = rgb
    return r > 120 and r > 2.0 * g and r > 2.0 * b


def _is_green(rgb):
    r, g, b = rgb
    return g > 90 and g > 1.6 * r and g > 1.3 * b


def test_gui_ran_to_the_end(gui):
    assert gui.get("done"), gui["errors"]
    assert gui["_rc"] == 0


def test_no_plotting_stack_in_the_gui_process(gui):
    # open3d's optional viewer (dash → plotly → narwhals) breaks isinstance(x, Sized) in the FreeCAD 1.x GUI
    assert gui["plotting_stack"] == []


def test_workbench_installed_and_active(gui):
    _no_error(gui, "workbench")
    assert gui["sys_path_has_repo"]
    assert "VoxInspectWorkbench" in gui["workbenches"]
    assert {"VoxInspect_ImportScan", "VoxInspect_Plan", "VoxInspect_AddCharacteristic", "VoxInspect_Segment",
            "VoxInspect_Inspect", "VoxInspect_Drawing", "VoxInspect_Preferences"} <= set(gui["commands"])
    assert len(gui["toolbar_actions"]) >= 7
    assert "freecad_voxinspect.workbench.app.importer" in gui["import_types"]["e57"]


def test_face_colours_annotations_and_icons(gui):
    _no_error(gui, "synthetic_results")
    p = gui["plate"]
    colors = preferences.verdict_colors()
    assert p["before_uniform"] and p["n_colors"] == p["n_faces"]
    for key, verdict in cases.EXPECTED_FACE_VERDICTS.items():
        assert p["face_colors"][key] == pytest.approx(colors[verdict], abs=2e-3), key
    assert p["verdicts"] == ["accept", "reject", "undecided", "accept", "not measured"]
    assert p["annotation_colors"][1] == pytest.approx(colors["reject"], abs=2e-3)
    assert p["annotation_texts"][1] == "D1 4.071 [3.97, 4.03] \u2717"
    assert p["result_icons"][1].endswith("ResultReject.svg") and p["result_icons"][0].endswith("ResultAccept.svg")
    assert p["undo_count"] == 1


def test_results_table_sorts_and_selects_faces(gui):
    _no_error(gui, "results_panel")
    panel = gui["panel"]
    assert panel["dialog"]
    assert panel["headers"][:9] == ["id", "verdict", "value", "deviation", "characteristic", "nominal",
                                    "lower limit", "upper limit", "U"]
    assert {"LeastSquares", "GaugeMin", "MinimumZone"} <= set(panel["headers"])
    assert panel["ids"] == ["T", "D1", "H1", "F1", "P1"]
    assert panel["sorted_by_value"][:3] == ["H1", "D1", "T"]  # value descending, not measured last
    faces = cases.plate_faces(cases.pin_plate())
    assert panel["selected"] == [faces["pin"]] and panel["selected_faces"] == 1
    assert panel["face_to_rows"] == ["H1"]  # a face picked in 3D selects its rows


def test_results_panel_fits_the_default_width_and_follows_undo(gui):
    _no_error(gui, "results_panel")
    panel = gui["panel"]
    w = panel["width"]
    assert w["form"] <= w["visible"] <= 320, w  # FreeCAD's default combo view, not a 1000 px panel
    assert w["verdict_right"] <= w["viewport"], w  # the verdict column is visible without scrolling
    assert w["buttons_right"] <= w["visible"], w  # no button cut off
    assert w["units"].endswith(" mm"), w
    assert panel["after_undo"]["refreshed"] and panel["after_undo"]["rows"] == 0, panel["after_undo"]
    assert "no inspection results" in panel["after_undo"]["summary"]
    assert panel["after_redo"]["rows"] == 5, panel["after_redo"]


def test_screenshot_red_pin_green_top(gui):
    _no_error(gui, "screenshot")
    shot = gui["screenshot"]
    assert Path(shot["path"]).exists()
    probes = shot["probes"]
    assert _is_red(probes["pin"]["rgb"]), probes
    assert _is_green(probes["top"]["rgb"]), probes
    assert (ARTIFACTS / "plate_annotated.png").exists()


def test_drawing_exported_with_coloured_balloons(gui):
    _no_error(gui, "drawing")
    d = gui["drawing"]
    assert d["pdf_size"] > 10_000 and d["svg_size"] > 10_000
    assert d["views"] == sorted(["Front (cavity_1)", "Right (cavity_1)", "Top (cavity_1)", "Isometric (cavity_1)"])
    assert d["balloons"][1] == "D1 4.071 +0.071 \u00d84 \u00b10.03 \u2717"  # id, actual, deviation, tolerance
    colors = preferences.verdict_colors()
    assert d["balloon_colors"][1] == pytest.approx(colors["reject"], abs=2e-3)
    assert d["balloon_colors"][0] == pytest.approx(colors["accept"], abs=2e-3)
    assert d["pages_after_rebuild"] == 1 and d["pages_after_undo"] == 0
    import matplotlib.image  # the page as PNG: red (rejected) and green (accepted) ink present

    img = matplotlib.image.imread(str(ARTIFACTS / "plate_drawing.png"))[..., :3] * 255.0
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    reds = int(np.count_nonzero((r > 120) & (r > 2.0 * g) & (r > 2.0 * b)))
    greens = int(np.count_nonzero((g > 90) & (g > 1.6 * r) & (g > 1.3 * b)))
    assert reds > 20 and greens > 20, (reds, greens)


def test_single_undo_in_the_gui(gui):
    _no_error(gui, "undo")
    u = gui["undo"]
    assert u["results_after"] == 0 and u["objects_after"] == 1  # only the part is left
    assert u["colors_after"] == 1  # faces back to one colour
    assert u["results_after_redo"] == 5 and u["colors_after_redo"] >= 4


def test_results_written_headless_get_colours_in_the_gui(gui):
    _no_error(gui, "headless_document")
    h = gui["headless"]
    assert h["colors_match"] and h["n_colors"] == len(cases.pin_plate().Faces)
    assert set(h["proxies"]) == {"ViewProviderResult"} and h["group_proxy"] == "ViewProviderResultGroup"



def test_documents_saved_by_the_old_code_open_in_the_gui(gui):
    _no_error(gui, "legacy_document")
    vps = ["freecad_voxinspect.workbench.gui.viewproviders.ViewProviderResult",
           "freecad_voxinspect.workbench.gui.viewproviders.ViewProviderResultGroup"]
    for key, h in gui["legacy"].items():
        assert h["proxies"] == ["freecad_voxinspect.workbench.app.objects.ResultGroupProxy",
                                "freecad_voxinspect.workbench.app.objects.ResultProxy",
                                "freecad_voxinspect.workbench.app.plan_objects.PlanObjectProxy"], key
        assert h["view_proxies"] == vps and h["colored"], key
        assert h["verdicts"] == ["reject", "accept"] and h["plan"] == ["T", "F"], key
    # saved in the GUI: the view providers come back from the file itself (the old module path's shim)
    assert gui["legacy"]["legacy_gui_fcstd"]["view_proxies_restored"] == vps


def test_scan_import_units_and_decimation(gui):
    _no_error(gui, "import_scan")
    assert gui["units_m"]["units"] == "m" and gui["units_m"]["factor"] == 1000.0
    s = gui["scan"]
    assert s["ok"] and s["type"] == "Points::Feature" and s["units_detected"] == "mm"
    assert s["full_points"] == s["PointCount"] and s["DisplayedPoints"] == s["kernel_points"] < s["PointCount"]


def test_segment_panel_previews_and_applies(gui):
    _no_error(gui, "segment_panel")
    s = gui["segment"]
    assert s["clusters"] >= 8 and s["preview_node"] and s["voxel_plot"] and s["variance_plot"]
    assert s["group_children"] == s["clusters"] and s["preview_removed"]
    assert s["scan_choices"] and not any(c.startswith("Cluster") for c in s["scan_choices"]), s["scan_choices"]
    assert s["palette_verdict_like"] == 0  # no cluster colour reads as a verdict
    assert s["variance_bins_shown"] == min(24, s["variance_bins_computed"])  # the bins the field asks for
    assert s["inspect_uses"] == {"voxels": "auto", "l2": pytest.approx(0.01), "bins": 24}  # Segment's settings
    assert gui["segment_scan_hidden_by_preview"]  # the preview's clusters are not drawn under the scan


def test_lever_inspection_rejects_the_pin(gui):
    _no_error(gui, "lever_inspection")
    lever = gui["lever"]
    assert lever["scan_input"] == "lever_cavity_1" and lever["table_rows"] == 5 and lever["progress"] == 100
    assert lever["group_name"] == "cavity_7"  # the cavity name typed in the panel
    assert set(lever["report"]) == {"pdf", "html", "csv"} and min(lever["report"].values()) > 200
    assert lever["verdicts"]["D1"] == "reject" and lever["verdicts"]["D2"] == "accept"
    assert lever["values"]["D1"] == pytest.approx(2.0, abs=0.005)
    colors = preferences.verdict_colors()
    assert lever["face_colors"]["D1"][0] == pytest.approx(colors["reject"], abs=2e-3)
    assert lever["face_colors"]["D2"][0] == pytest.approx(colors["accept"], abs=2e-3)
    assert lever["deviation"]["clouds"] == 1 and lever["deviation"]["mode"] == "Color"
    # Results mode: the part shaded by verdict and nothing else; the panel's toggles show the state and drive it.
    assert lever["results_mode"] == {"faces": True, "colour map": False, "labels": False, "scan": False}
    assert lever["layer_boxes"] == lever["results_mode"]
    assert lever["toggled"]["colour map"] and not lever["toggled"]["faces"]
    # The rejected pin is drawn red on screen (the part was selected before the run: the selection highlight,
    # FreeCAD's green, must not paint it "accept").
    r, g, b = gui["lever_pin_pixel"]
    assert r > 1.5 * g and r > 1.5 * b and r > 90, gui["lever_pin_pixel"]
    assert (ARTIFACTS / "lever_results.png").exists() and (ARTIFACTS / "lever_drawing.png").exists()


def test_surface_map_colours_the_cad_by_deviation(gui):
    _no_error(gui, "lever_inspection")
    m = gui["surface_map"]
    assert m["built"] and m["visible"] and not m["deviation_cloud_visible"], m
    assert m["scanned"] > 0.5 * m["vertices"], m  # most of the part was scanned (the table face was not)
    assert m["median_abs"] < 0.02, m  # a good scan of the nominal: µm-level deviations
    r, g, b = m["bar_pixel"]
    assert r > 1.3 * g and b > 1.3 * g, m["bar_pixel"]  # the colour bar's +limit end (magenta), no green
    assert m["pick"] is not None and m["pick"]["deviation"] is not None, m["pick"]
    assert abs(m["pick"]["deviation"]) < 0.02, m["pick"]
    assert (ARTIFACTS / "lever_surface_map.png").exists()


def _overlap(a, b) -> bool:
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    return ax < bx + bw and bx < ax + aw and ay < by + bh and by < ay + ah


def test_callouts_do_not_overlap_and_follow_the_view(gui):
    _no_error(gui, "lever_inspection")
    c = gui["callouts"]
    w, h = c["view"]
    assert c["labels_layer"] and c["hidden"]
    for name in ("iso", "front"):
        boxes = c[name]
        assert sorted(boxes) == ["D1", "D2", "F1", "H1", "T"], boxes
        rects = list(boxes.values())
        for i, a in enumerate(rects):
            x, y, bw, bh = a
            assert 0 <= x and x + bw <= w and 0 <= y and y + bh <= h, (name, a, w, h)  # inside the view
            for b in rects[i + 1:]:
                assert not _overlap(a, b), (name, a, b)
    assert c["iso"] != c["front"]  # re-placed when the camera turned
    for ident, (ax, ay) in c["anchors_iso"].items():  # no box hides a feature a leader points at
        for other, (x, y, bw, bh) in c["iso"].items():
            assert not (x <= ax <= x + bw and y <= ay <= y + bh), (ident, other)
    assert (ARTIFACTS / "lever_callouts.png").exists()


def test_commands_open_panels_and_preferences_round_trip(gui):
    _no_error(gui, "commands_and_preferences")
    assert all(gui["commands_opened"].values()), gui["commands_opened"]
    fits = gui["panel_fits"]
    assert len(fits) == 5, fits
    for name, f in fits.items():  # every panel usable at FreeCAD's default task-panel width
        assert f["form"] <= f["visible"] <= 320 and f["right"] <= f["visible"], (name, f)
    assert gui["preferences_icon"]  # FreeCAD shows resources/icons/preferences-<group>.svg for the page
    p = gui["preferences"]
    assert p["voxels"] == "32x16x8" == p["reloaded_voxels"] and p["instrument_u"] == pytest.approx(0.005)
    assert p["reject"] == pytest.approx((0.8, 0.0, 0.2), abs=3e-3)


def test_plan_panel(gui):
    _no_error(gui, "plan_panel")
    p = gui["plan"]
    assert p["imported"] == 5 and p["rows_after_add"] == 6 and p["rows_after_delete"] == 5
    assert p["suggested_pin"] == pytest.approx(2.0)
    d = p["dialog"]
    pins = cases.find_faces(_lever_shape(), "Cylinder", 1.0)
    assert d["faces"] == [pins[1]]
    assert d["first"][:4] == ["diameter", pytest.approx(2.0), "-0.05", "0.05"]  # type and nominal from the geometry
    assert d["radius"] == ["radius", pytest.approx(1.0), pytest.approx(-0.05)]
    assert d["geometric"] == ["cylindricity", 0.0, None, pytest.approx(0.05)]
    assert d["first"][4] == " mm"  # unit on the quantity fields
    assert d["picked"] == [pins[0]] and d["saved"][1] == [pins[0]] and d["rows_after_save"] == 6
    assert d["editor_closed"] and not d["modal"]
    assert p["features_cell"].startswith("Face") and ";" not in p["features_cell"]
    assert p["nominal_cell"].endswith(" mm")
    hole = cases.find_faces(_lever_shape(), "Cylinder", 1.5)
    assert p["row_selection"] == sorted(hole), p["row_selection"]
    assert p["cancel"]["changes"] >= 4 and p["cancel"]["rows_after_cancel"] == 0, p["cancel"]
    assert p["kept_after_ok"] == 5


def _lever_shape():
    from freecad_voxinspect.workbench.app.parts import build_part

    return build_part("latching_lever")[0]


def test_cancel_leaves_the_document_unchanged(gui):
    _no_error(gui, "cancel")
    c = gui["cancel"]
    assert c["returned"] and c["stage"].startswith("cancelled") and c["max_fraction"] < 0.9
    assert c["unchanged"] and c["undo_unchanged"] and "cancelled" not in c["groups"]
