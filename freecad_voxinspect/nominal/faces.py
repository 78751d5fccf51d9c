"""Nominal geometry as plain data: the CAD faces (``FaceN`` in FreeCAD's order) that alignment, matching,
measurement, scan planning and the virtual scanner consume. Built from a FreeCAD shape by
``freecad_voxinspect.workbench.app.shapes``; nothing here imports FreeCAD.

Conventions: lengths in mm; every normal is *outward* (from material to air); a cylinder face is
``convex`` for a pin/boss (outward normal points away from the axis) and not convex for a hole/bore.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SURFACE_KINDS = ("plane", "cylinder", "cone", "sphere", "torus", "other")


@dataclass(frozen=True)
class NominalFace:
    """One B-rep face: its analytic surface, extent and a tessellation with outward triangle normals.

    ``params`` by kind — plane: ``normal`` (3,), ``point`` (3,), ``offset`` (= normal·point);
    cylinder: ``axis`` (3,, unit), ``center`` (3,, a point on the axis), ``radius``, ``convex`` (bool);
    cone: ``axis``, ``apex``, ``half_angle`` (rad); sphere: ``center``, ``radius``, ``convex``;
    torus: ``axis``, ``center``, ``major_radius``, ``minor_radius``; other: {}.
    """

    name: str
    kind: str
    params: dict
    area: float
    bbox: np.ndarray
    neighbours: tuple = ()
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))
    triangle_normals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def index(self) -> int:
        """1-based FreeCAD index (``Face3`` → 3)."""
        return int(self.name[4:])


@dataclass(frozen=True)
class Nominal:
    """A whole part: faces in FreeCAD order plus mass properties (for scan planning)."""

    name: str
    faces: tuple
    volume: float = 0.0
    center_of_mass: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bbox: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))

    def face(self, name: str) -> NominalFace:
        """The face called ``name`` (``"Face3"``); KeyError lists the valid range."""
        for f in self.faces:
            if f.name == name:
                return f
        raise KeyError(f"no face '{name}' in {self.name} (valid: Face1 … Face{len(self.faces)})")

    @property
    def face_names(self) -> list:
        return [f.name for f in self.faces]

    def mesh(self) -> tuple:
        """The whole tessellation: vertices (V,3), triangles (T,3), outward normals (T,3), face index per
        triangle (T,) — 0-based into ``faces``."""
        verts, tris, normals, owner = [], [], [], []
        base = 0
        for i, f in enumerate(self.faces):
            verts.append(f.vertices)
            tris.append(f.triangles + base)
            normals.append(f.triangle_normals)
            owner.append(np.full(len(f.triangles), i, dtype=np.int64))
            base += len(f.vertices)
        if not verts:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 3)), np.zeros(0, np.int64)
        return np.vstack(verts), np.vstack(tris), np.vstack(normals), np.concatenate(owner)
