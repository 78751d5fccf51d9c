"""``python -m freecad_voxinspect`` is the ``voxinspect`` CLI."""

from freecad_voxinspect.cli import main

raise SystemExit(main())
