"""``make demo``: the whole inspection on the bundled sample, from CAD to verdicts, in a few seconds.

1. builds the sample part (the thesis' latching lever: a plate with two Ø2 pins and a Ø3 hole) as STEP, and a
   protocol CSV with its characteristics;
2. scans a moulded sample virtually — its first pin came out Ø1.97 — in a random pose (σ 4 µm, outliers);
3. segments the scan (cluster table + PNG of the coloured clusters);
4. inspects it: alignment, matching, measurement, ISO 14253-1 verdicts → results.json / results.csv;
5. writes the verdicts into a FreeCAD document (lever_inspected.FCStd) and, where a display can be faked
   (xvfb-run), a screenshot of the coloured part and the annotated drawing (PDF + PNG).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

PROTOCOL = """id,characteristic,features,nominal,lower,upper,datum
PIN1,diameter,Face7,2.0,-0.02,0.02,
PIN2,diameter,Face8,2.0,-0.02,0.02,
HOLE,diameter,Face9,3.0,-0.02,0.03,
THICK,distance,Face3;Face5,2.0,-0.02,0.02,
FLAT,flatness,Face5,0,,0.01,
PAR,parallelism,Face5,0,,0.01,Face3
POS1,position,Face7,0,,0.05,A
A,datum,Face3,,,,
"""


def _lever(pin1_d: float = 2.0):
    from freecad_voxinspect.workbench.app import import_freecad

    FreeCAD = import_freecad()
    import Part

    shape = Part.makeBox(40.0, 16.0, 2.0)
    for x, d in ((8.0, pin1_d), (16.0, 2.0)):
        shape = shape.fuse(Part.makeCylinder(d / 2, 3.0, FreeCAD.Vector(x, 8.0, 2.0)))
    shape = shape.cut(Part.makeCylinder(1.5, 4.0, FreeCAD.Vector(32.0, 8.0, -1.0)))
    return shape.removeSplitter()


def cluster_png(points: np.ndarray, labels: np.ndarray, path: Path) -> None:
    """A 3-D scatter of (a subsample of) the scan coloured by cluster; unassigned points grey."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    idx = rng.choice(len(points), min(len(points), 40000), replace=False)
    p, lab = points[idx] - points.mean(axis=0), labels[idx]
    _, _, vt = np.linalg.svd(p[::10], full_matrices=False)
    p = p @ vt.T  # the part's own axes, so the view is readable whatever the scan's pose
    cmap = plt.get_cmap("tab20")
    colors = np.where(lab[:, None] >= 0, cmap((lab % 20) / 19.0), (0.7, 0.7, 0.7, 1.0))
    fig = plt.figure(figsize=(8, 5), dpi=110)
    ax = fig.add_subplot(projection="3d")
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=colors, s=0.4, depthshade=False)
    ax.set_box_aspect(np.ptp(p, axis=0) + 1e-9)
    ax.set_axis_off()
    ax.set_title(f"{labels.max() + 1} clusters, {np.count_nonzero(labels < 0)} points unassigned")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


GUI_SCRIPT = r'''
import json, os, traceback
from PySide import QtCore
import FreeCAD as App, FreeCADGui as Gui
JOB = json.load(open(os.environ["VOXINSPECT_DEMO_JOB"]))
def main():
    out = {}
    try:
        Gui.activateWorkbench("VoxInspectWorkbench")
        doc = App.openDocument(JOB["fcstd"])
        from PySide import QtGui
        from pivy import coin
        from freecad_voxinspect.workbench.app import api, document
        from freecad_voxinspect.workbench.gui import results_view
        for obj in doc.Objects:  # the raw scan (in its scanner pose) and the clusters are not the picture
            if obj.TypeId.startswith("Points::") and obj.ViewObject is not None:
                obj.ViewObject.Visibility = False
        from freecad_voxinspect.workbench.gui import callouts
        groups = list(document.result_groups(doc))
        for g in groups:  # what a user sees after a run: the results mode plus the callouts
            document.apply_face_colors(g)
            results_view.results_mode(g)
        QtGui.QApplication.processEvents()
        view = Gui.ActiveDocument.ActiveView
        view.viewIsometric(); Gui.SendMsgToActiveView("ViewFit")
        QtGui.QApplication.processEvents()
        for g in groups:
            results_view.show_layers(g, labels=True)
            callouts.show(g)  # zoom out so that the two columns of boxes are free, then lay them out
        QtGui.QApplication.processEvents()
        coin.SoDB.getSensorManager().processDelayQueue(True)  # the callouts' camera sensors fire
        w, h = view.getSize()
        view.saveImage(JOB["png"], w, h, "White")
        api.export_drawing(doc, JOB["pdf"], JOB["svg"])
        out["ok"] = True
    except Exception:
        out["error"] = traceback.format_exc()
    json.dump(out, open(JOB["result"], "w"))
    for d in list(App.listDocuments().values()):
        App.closeDocument(d.Name)
    QtCore.QTimer.singleShot(0, Gui.getMainWindow().close)
    QtCore.QTimer.singleShot(8000, lambda: os._exit(3))
QtCore.QTimer.singleShot(0, main)
'''


def gui_pictures(out: Path, fcstd: Path) -> str:
    """Screenshot + drawing through the real FreeCAD GUI under xvfb-run; returns a status line."""
    if not shutil.which("xvfb-run") or not shutil.which("freecad"):
        return "skipped the screenshot and drawing (xvfb-run or freecad missing)"
    home = out / "gui-home"
    subprocess.run([sys.executable, "-m", "freecad_voxinspect.install", "--home", str(home)], check=True,
                   stdout=subprocess.DEVNULL)
    job = {"fcstd": str(fcstd.resolve()), "png": str((out / "inspected.png").resolve()),
           "pdf": str((out / "drawing.pdf").resolve()), "svg": str((out / "drawing.svg").resolve()),
           "result": str((out / "gui-result.json").resolve())}
    (out / "gui-job.json").write_text(json.dumps(job))
    script = out / "demo_gui.py"
    script.write_text(GUI_SCRIPT)
    env = dict(os.environ, HOME=str(home.resolve()), QTWEBENGINE_DISABLE_SANDBOX="1",
               VOXINSPECT_DEMO_JOB=str((out / "gui-job.json").resolve()))
    subprocess.run(["timeout", "240", "xvfb-run", "-a", "-s", "-screen 0 1280x1024x24", "freecad", str(script)],
                   env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        res = json.loads(Path(job["result"]).read_text())
    except (OSError, ValueError):
        return "the FreeCAD GUI did not report back (see demo-out/gui-home)"
    if not res.get("ok"):
        return "the FreeCAD GUI failed: " + res.get("error", "?").strip().splitlines()[-1]
    if shutil.which("pdftoppm"):
        subprocess.run(["pdftoppm", "-png", "-r", "70", "-singlefile", job["pdf"], str(out / "drawing")],
                       stderr=subprocess.DEVNULL)
    return f"screenshot {out / 'inspected.png'}, drawing {out / 'drawing.pdf'}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="demo-out")
    parser.add_argument("--no-gui", action="store_true", help="skip the screenshot and the drawing")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    from freecad_voxinspect.cloud.io import write_cloud
    from freecad_voxinspect.cli.inspect import write_csv
    from freecad_voxinspect.cli.segment import format_table
    from freecad_voxinspect.workbench.app.parts import save_step
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape
    from freecad_voxinspect.pipeline.inspection import inspect_files
    from freecad_voxinspect.segment.pipeline import segment
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    print("1. sample part: latching lever 40×16×2 with two Ø2 pins and a Ø3 hole")
    step = save_step(_lever(), out / "lever.step")
    (out / "protocol.csv").write_text(PROTOCOL)
    print(f"   {step}, {out / 'protocol.csv'}")

    print("2. virtual scan of a moulded sample (pin 1 came out Ø1.97), random pose, σ = 4 µm, 0.15 % outliers")
    made = nominal_from_shape(_lever(pin1_d=1.97), "moulded lever")
    scan = virtual_scan(made, spacing=0.05, sigma=0.004, outlier_fraction=0.0015, seed=7)
    write_cloud(out / "scan.ply", scan.points)
    print(f"   {len(scan.points)} points → {out / 'scan.ply'}")

    print("3. segmentation")
    seg = segment(scan.points, seed=0)
    print("   " + format_table(seg).replace("\n", "\n   "))
    print(f"   {len(seg.clusters)} clusters in {seg.timings['total']:.2f} s (grid {'x'.join(map(str, seg.grid.shape))})")
    cluster_png(scan.points, seg.labels, out / "clusters.png")
    (out / "segments.json").write_text(json.dumps(seg.to_json(), indent=1))

    print("4. inspection (no manual alignment)")
    result = inspect_files(out / "lever.step", out / "scan.ply", out / "protocol.csv", seed=0)
    (out / "results.json").write_text(json.dumps(result, indent=1, default=float))
    write_csv(out / "results.csv", result)
    print(f"   aligned: rms {result['alignment']['rms'] * 1000:.2f} µm, {result['alignment']['fitness']:.1%} of the "
          f"points on the CAD, in {result['timings']['total']:.1f} s")
    for c in result["characteristics"]:
        val = "—" if c["value"] is None else f"{c['value']:.4f}"
        lim = f"[{c['lower_limit'] if c['lower_limit'] is not None else '':>6}, {c['upper_limit']}]"
        u = "" if c["uncertainty"] is None else f"± {c['uncertainty'] * 1000:.1f} µm"
        print(f"   {c['id']:6} {c['characteristic']:12} {val:>9} {u:12} {lim:18} {c['verdict']}")

    print("5. results into a FreeCAD document")
    from freecad_voxinspect.workbench.app import import_freecad

    FreeCAD = import_freecad()
    from freecad_voxinspect.workbench.app import api

    doc = FreeCAD.newDocument("LeverInspection")
    part = api.load_part(doc, out / "lever.step", name="Lever")
    api.inspect(doc, part, str(out / "scan.ply"), str(out / "protocol.csv"), name="Cavity1")
    fcstd = (out / "lever_inspected.FCStd").resolve()
    doc.saveAs(str(fcstd))
    FreeCAD.closeDocument(doc.Name)
    print(f"   {fcstd}")
    if not args.no_gui:
        print("   " + gui_pictures(out, fcstd))
    print(f"done in {time.perf_counter() - t0:.1f} s; open {fcstd} in FreeCAD (VoxInspect workbench) "
          f"to see the coloured faces")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
