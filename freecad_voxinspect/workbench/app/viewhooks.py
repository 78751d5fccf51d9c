"""What the GUI adds to the objects the app writes (view providers, view colours, the results view).

The app never imports gui or Qt, so the direction is reversed: the gui registers its decorators here when the
workbench starts (``gui.workbench.register_gui_hooks``, run by InitGui.py) and a make function calls them only
when ``FreeCAD.GuiUp`` — FreeCAD's Draft does the same with ``if App.GuiUp: ViewProvider(obj.ViewObject)``.
Headless, or in a GUI session without the workbench, :func:`call` does nothing; a document written that way gets
its view providers when it is opened in the GUI (the workbench's document observer).
"""

from __future__ import annotations

_HOOKS: dict = {}

#: the hooks a make function may call, and what they receive
NAMES = {
    "results": "(group, result objects, annotation group, nominal object, face colours, verdict colours) "
               "after ``objects.write_results``",
    "inspection": "(doc, nominal object, group name, nominal model, deviation or None, results, progress) "
                  "after ``api.inspect`` wrote its results",
}


def register(name: str, function) -> None:
    """Install the GUI's decorator ``name`` (one of :data:`NAMES`; a second registration replaces the first)."""
    if name not in NAMES:
        raise KeyError(f"unknown view hook '{name}' (one of {', '.join(NAMES)})")
    _HOOKS[name] = function


def call(name: str, *args, **kwargs):
    """Run the decorator ``name`` when the GUI is up and registered one; returns its value, else None."""
    import FreeCAD

    function = _HOOKS.get(name)
    if function is None or not FreeCAD.GuiUp:
        return None
    return function(*args, **kwargs)
