"""Old module paths of the FreeCAD shell, kept so that documents saved before the shell moved to
``freecad_voxinspect.workbench`` still open: an FCStd names each proxy's Python class by module path
(``freecad_voxinspect.freecad.document.ResultProxy``). Nothing in the package imports this; new code imports
``freecad_voxinspect.workbench.app`` / ``.gui``.
"""
