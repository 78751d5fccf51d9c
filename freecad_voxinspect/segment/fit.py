"""The segmentation's plane and cylinder fits — re-exported from ``freecad_voxinspect.primitives`` (the one
kernel per surface type, shared with the matching and the measurement). Kept for the segmentation stages and
``register/match.py`` that import these names from here.
"""

from __future__ import annotations

from freecad_voxinspect.common.arrays import orthonormal_frame as orthonormal_basis
from freecad_voxinspect.primitives.cylinder import CylinderFit, axis_distances, fit_cylinder
from freecad_voxinspect.primitives.lm import levenberg_marquardt
from freecad_voxinspect.primitives.plane import PlaneFit, fit_plane

__all__ = ["CylinderFit", "PlaneFit", "axis_distances", "fit_cylinder", "fit_plane", "levenberg_marquardt",
           "orthonormal_basis"]
