"""The names scripts and older modules import from ``document``: the result objects and their make function
(:mod:`~freecad_voxinspect.workbench.app.objects`) and the text of a result
(:mod:`~freecad_voxinspect.workbench.app.labels`). Nothing is defined here; ``ResultProxy`` / ``ResultGroupProxy``
stay importable by this path for documents that name it.
"""

from freecad_voxinspect.workbench.app.labels import (  # noqa: F401
    SYMBOLS,
    VERDICTS,
    WORDS,
    absolute_limits,
    annotation_text,
    face_index,
    face_verdicts,
    flatten_methods,
    limits_text,
    value_text,
    worst_verdict,
)
from freecad_voxinspect.workbench.app.objects import (  # noqa: F401
    GROUP_TYPE,
    NAN,
    RESULT_TYPE,
    ResultGroupProxy,
    ResultProxy,
    apply_face_colors,
    face_anchor,
    face_colors,
    group_results,
    is_result,
    is_result_group,
    result_groups,
    results_of,
    write_results,
)
