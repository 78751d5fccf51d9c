"""voxinspect: automatic inspection of injection-moulded parts from laser scans.

The package root is the functional core (numpy/scipy/open3d, never FreeCAD); the FreeCAD shell lives in
``freecad_voxinspect.freecad`` and is the only place that imports FreeCAD or Qt.
"""

__version__ = "0.1.0"
