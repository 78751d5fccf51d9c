"""The workbench GUI: commands, view providers, task panels, overlays. Panels call ``workbench.app.api``."""
