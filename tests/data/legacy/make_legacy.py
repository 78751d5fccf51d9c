"""Run with the OLD code (commit 99be49b, PYTHONPATH=/tmp/old-vox): a small headless inspection of the gauge
block (virtual scan, plan.json written into the document as an inspection plan) saved as an FCStd::

    git -C /work/main worktree add /tmp/old-vox 99be49b
    cd /tmp/old-vox && PYTHONPATH=/tmp/old-vox python make_legacy.py legacy_results_plan.FCStd
"""
import json, sys, tempfile
from pathlib import Path
from freecad_voxinspect.freecad import import_freecad
FreeCAD = import_freecad()
import Part  # noqa
from freecad_voxinspect.cloud import write_cloud
from freecad_voxinspect.freecad import api, document, plan_objects
from freecad_voxinspect.freecad.parts import build_part, save_step
from freecad_voxinspect.freecad.shapes import nominal_from_shape
from freecad_voxinspect.plan.model import Plan
from freecad_voxinspect.virtualscan import virtual_scan

out = Path(sys.argv[1])
tmp = Path(tempfile.mkdtemp())
shape = build_part("gauge_block")[0]
step = save_step(shape, tmp / "gauge.step")
scan = virtual_scan(nominal_from_shape(shape, "gauge"), spacing=0.4, sigma=0.004, seed=3)
write_cloud(tmp / "gauge_cavity_3.ply", scan.points)
top = next(f"Face{i}" for i, f in enumerate(shape.Faces, 1) if abs(f.CenterOfMass.z - 2.0) < 1e-9)
bottom = next(f"Face{i}" for i, f in enumerate(shape.Faces, 1) if abs(f.CenterOfMass.z) < 1e-9)
plan = {"source": "json", "units": "mm", "datums": [{"label": "A", "features": [bottom]}], "characteristics": [
    {"id": "T", "characteristic": "distance", "features": [top, bottom], "nominal": 2.0, "lower": 0.01, "upper": 0.03},
    {"id": "F", "characteristic": "flatness", "features": [top], "nominal": 0.0, "lower": None, "upper": 0.02}]}
(tmp / "plan.json").write_text(json.dumps(plan))
doc = FreeCAD.newDocument("Legacy")
part = api.load_part(doc, step)
plan_objects.write_plan(doc, part, Plan.read(tmp / "plan.json"))
objs = api.inspect(doc, part, str(tmp / "gauge_cavity_3.ply"), None, name="cavity 3", deviation=False)
print([(o.CharacteristicId, o.Verdict, o.Value) for o in objs], len(scan.points))
doc.saveAs(str(out))
for o in doc.Objects:
    print(o.Name, o.TypeId, type(getattr(o, "Proxy", None)).__module__ if hasattr(o, "Proxy") else "")
