"""The FreeCAD workbench: ``app`` (document objects, make functions and the public ``api``; works headless)and ``gui`` (commands, view providers, panels). ``app`` never imports ``gui``."""
