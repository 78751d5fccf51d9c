"""The segmentation's plane and cylinder fits — re-exported from ``freecad_voxinspect.primitives`` (the one
kernel per surface type, shared with the matching and the measurement) for the modules that import these names
from here (``segment/refine.py``, ``segment/pipeline.py``, ``register/match.py``). New code imports from
``primitives`` (and the frame from ``common.arrays.orthonormal_frame``).
"""

from __future__ import annotations

from freecad_voxinspect.common.arrays import orthonormal_frame as orthonormal_basis
from freecad_voxinspect.primitives.cylinder import axis_distances, fit_cylinder
from freecad_voxinspect.primitives.plane import fit_plane

__all__ = ["axis_distances", "fit_cylinder", "fit_plane", "orthonormal_basis"]
