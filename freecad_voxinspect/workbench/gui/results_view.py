"""What the 3D view shows of an inspection: the results mode and its layers.

After a run a ZEISS INSPECT or PolyWorks user sees the part shaded by verdict and nothing else; everything else
is a layer switched on when wanted. The layers of a result group:

* ``faces`` — the inspected part, its faces coloured by the worst verdict of their characteristics;
* ``colour map`` — the surface comparison map (surface_map.py: the CAD's faces coloured by the scan's deviation,
  with a colour bar) where one was computed this session, else the deviation cloud and its colour bar (the
  group's ``VoxInspectDeviation`` child);
* ``labels`` — the callouts of the characteristics (callouts.py: a box per characteristic with a leader, laid
  out without overlaps); where no 3D view can hold them, the group's plain 3D annotations (its notes);
* ``scan`` — the scans of the document (in their scanner pose).

Segmentation clusters are never part of the results view: :func:`results_mode` hides them. Visibility is a
view property, not document data, so switching layers adds nothing to the Undo stack. Headless (no view
objects) every function is a no-op that returns what it would have shown.
"""

from __future__ import annotations

LAYERS = ("faces", "colour map", "labels", "scan")
#: The results mode: the part shaded by verdict and nothing else.
RESULTS_MODE = {"faces": True, "colour map": False, "labels": False, "scan": False}


def _is_cloud(obj) -> bool:
    return obj.isDerivedFrom("Points::Feature")


def is_cluster(obj) -> bool:
    """A segmentation cluster cloud (made by the Segment panel)."""
    return _is_cloud(obj) and hasattr(obj, "ClusterId")


def is_scan(obj) -> bool:
    """A scan cloud: a point cloud the workbench did not derive (not a cluster, not a deviation map)."""
    return _is_cloud(obj) and not hasattr(obj, "ClusterId") and not hasattr(obj, "DeviationLimit")


def _children(group) -> list:
    return list(getattr(group, "Group", None) or ())


def layer_objects(group) -> dict:
    """{layer: [document objects]} of a result group."""
    out = {name: [] for name in LAYERS}
    nominal = getattr(group, "Nominal", None)
    if nominal is not None:
        out["faces"].append(nominal)
    for child in _children(group):
        if child.Name.startswith("VoxInspectDeviation"):
            out["colour map"] += [child] + _children(child)
        elif child.Name.startswith("VoxInspectNotes"):
            out["labels"] += [child] + _children(child)
    out["scan"] = [o for o in group.Document.Objects if is_scan(o)]
    return out


def _visible(obj) -> bool | None:
    vo = getattr(obj, "ViewObject", None)
    return None if vo is None else bool(vo.Visibility)


def layers(group) -> dict:
    """{layer: shown?}: a layer counts as shown when any of its objects is visible (False when it has none)."""
    from freecad_voxinspect.workbench.gui import callouts

    out = {}
    for name, objs in layer_objects(group).items():
        states = [v for v in map(_visible, objs) if v is not None]
        out[name] = any(states)
    boxes = callouts.get(group)
    if boxes is not None:
        out["labels"] = boxes.visible
    from freecad_voxinspect.workbench.gui import surface_map

    smap = surface_map.get(group)
    if smap is not None:
        out["colour map"] = smap.visible
    return out


def _set_visible(objects, on: bool) -> None:
    for obj in objects:
        vo = getattr(obj, "ViewObject", None)
        if vo is not None:
            vo.Visibility = on


def _overlay(group, layer: str, on: bool) -> bool:
    """Show or hide the view-data overlay of ``layer`` (callouts for labels, the surface map for the colour
    map); False when the layer has none (headless, no 3D view, no map this session)."""
    if layer == "labels":
        from freecad_voxinspect.workbench.gui import callouts

        return callouts.show(group, on) is not None
    if layer == "colour map":
        from freecad_voxinspect.workbench.gui import surface_map

        smap = surface_map.get(group)
        if smap is not None:
            smap.set_visible(on)
            return True
    return False


def show_layers(group, **shown) -> dict:
    """Switch layers on or off: ``show_layers(group, faces=True, colour_map=False, labels=True, scan=False)``
    (keyword ``colour_map`` for the "colour map" layer; layers not named keep their state). Returns
    :func:`layers`."""
    wanted = {k.replace("_", " "): bool(v) for k, v in shown.items() if v is not None}
    unknown = set(wanted) - set(LAYERS)
    if unknown:
        raise ValueError(f"unknown layer(s) {sorted(unknown)}; layers are {', '.join(LAYERS)}")
    objects = layer_objects(group)
    for name, on in wanted.items():
        # the callouts and the surface map (view data) replace the labels' and the colour map's document objects
        replaced = _overlay(group, name, on)
        _set_visible(objects[name], False if replaced else on)
    return layers(group)


def results_mode(group) -> dict:
    """The view after a run: the part shaded by verdict, nothing else (clusters hidden, other layers off, and the
    part deselected — FreeCAD's green selection highlight would paint every face "accept" green)."""
    import FreeCAD

    if FreeCAD.GuiUp:
        import FreeCADGui

        FreeCADGui.Selection.clearSelection()
    _set_visible([obj for obj in group.Document.Objects if is_cluster(obj)], False)
    return show_layers(group, **{k.replace(" ", "_"): v for k, v in RESULTS_MODE.items()})


def _surface_map(group, nominal, dev: tuple, results: dict) -> None:
    """The surface comparison map of a fresh inspection (GUI only; a failure leaves the deviation cloud)."""
    import FreeCAD
    import numpy as np

    from freecad_voxinspect.workbench.app.deviation import nice_limit
    from freecad_voxinspect.workbench.gui import surface_map

    try:
        data = surface_map.compute(nominal, dev[0])
        finite = data["dev"][np.isfinite(data["dev"])]
        surface_map.register(group, data, nice_limit(finite if len(finite) else dev[1]),
                             surface_map.tolerance_band(results.get("characteristics")))
    except Exception as exc:  # noqa: BLE001 (a display aid: never lose the inspection over it)
        FreeCAD.Console.PrintWarning(f"VoxInspect: no surface map for {group.Label}: {exc}\n")


def show_inspection(doc, nominal_obj, name: str, nominal, dev, results: dict, progress) -> None:
    """After ``api.inspect`` wrote the group ``name``: its surface map (when there is a deviation) and the results
    mode (the ``"inspection"`` view hook, see :mod:`freecad_voxinspect.workbench.app.viewhooks`)."""
    from freecad_voxinspect.workbench.app import objects

    for group in objects.result_groups(doc, nominal_obj):
        if group.ResultName == name:
            if dev is not None and len(dev[0]):
                progress(0.97, "surface map")
                _surface_map(group, nominal, dev, results)
            results_mode(group)


def register_hooks() -> None:
    """Install :func:`show_inspection` as the app's ``"inspection"`` view hook (the workbench does this at start-up)."""
    from freecad_voxinspect.workbench.app import viewhooks

    viewhooks.register("inspection", show_inspection)
