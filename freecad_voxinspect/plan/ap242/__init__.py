"""Semantic PMI of a STEP AP242 file → :class:`~freecad_voxinspect.plan.model.Plan` (OCP, never FreeCAD).

Design. OpenCASCADE (``STEPCAFControl_Reader`` in GD&T mode) reads the B-rep into an XCAF document;
the root shape's face map (``TopExp.MapShapes(root, FACE)``, = FreeCAD's ``Part.read(f).Faces``
order) names faces ``FaceN``. XCAF's ``DimTolTool`` alone is not enough: OCCT 7.8 stores the lower
deviation unsigned, ignores limits-and-fits classes, drops tolerances that share a toleranced
feature (composite frames) or carry a per-unit-area zone, and loses datum features given through
``ITEM_IDENTIFIED_REPRESENTATION_USAGE``. So the semantics are read from the file text
(:mod:`~freecad_voxinspect.plan.p21`), following AP242's shape aspects down to the B-rep items, and
every item is turned into faces through OCCT's own transfer map (``STEPConstruct.FindShape``) — the
same link XCAF uses. XCAF's GD&T is kept as a cross-check and as a fallback for face references.

The package, one job a module:

- :mod:`.units` — the file's length and plane-angle units (→ mm, degrees) and measure values;
- :mod:`.brep` — the B-rep read by OCCT (XCAF): STEP items → ``FaceN`` indices, XCAF's own GD&T;
- :mod:`.semantics` — the AP242 PMI entities (dimensions, tolerances, datums) → characteristic
  records; the mapping to our names and the modifier strings are described there;
- :mod:`.reader` — :func:`read_ap242` / :func:`read_ap242_detailed`: the three put together into a plan.
"""

from freecad_voxinspect.plan.ap242.reader import Ap242Read, has_semantic_pmi, read_ap242, read_ap242_detailed
from freecad_voxinspect.plan.ap242.semantics import TOLERANCE_TYPES

__all__ = ["Ap242Read", "TOLERANCE_TYPES", "has_semantic_pmi", "read_ap242", "read_ap242_detailed"]
