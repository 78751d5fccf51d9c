"""The acquisition hardware as plain data: a laser line scanner on an indexable head, the CMM that moves it and
the measuring table. Defaults follow the thesis' set-up (Chapter 2 §2): Nikon LC15Dx line scanner on a
3Coord Hera 12.09.07 portal CMM with a 500 × 360 mm table.

Frames: *table* coordinates have their origin at the table's front-left corner, x along the long side,
z up from the table top; *machine* coordinates = table coordinates + ``Table.origin``. A laser ``direction``
is the beam direction (scanner → part, so its z is negative); the head is described by its tilt from the
vertical and the azimuth (degrees) of the beam's horizontal component.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LineScanner:
    """A laser line scanner: line of ``points_per_line`` points, ``fov_width`` wide, sharp over
    ``depth_of_field`` centred ``stand_off`` mm in front of the window. ``line_pitch`` is the spacing of
    successive lines along a sweep (sets the sweep speed); the body is modelled as a capsule for collisions."""

    name: str = "LC15Dx"
    points_per_line: int = 900
    point_spacing: float = 0.022
    points_per_second: float = 70000.0
    fov_width: float = 18.0
    depth_of_field: float = 15.0
    stand_off: float = 60.0
    max_incidence_deg: float = 60.0
    line_pitch: float = 0.1
    body_radius: float = 30.0
    body_length: float = 120.0

    @property
    def lines_per_second(self) -> float:
        return self.points_per_second / self.points_per_line

    @property
    def sweep_speed(self) -> float:
        """Sweep speed in mm/s (one line every ``line_pitch`` mm)."""
        return self.lines_per_second * self.line_pitch


@dataclass(frozen=True)
class CMM:
    """A portal CMM with an indexable head: strokes (mm), positioning speed/acceleration, the head positions
    the planner may use (tilts × azimuths, degrees) and the time to index the head."""

    name: str = "3Coord Hera 12.09.07"
    strokes: tuple = (1200.0, 850.0, 700.0)
    max_speed: float = 750.0
    acceleration: float = 500.0
    tilts_deg: tuple = (0.0, 30.0, 45.0, 60.0)
    azimuths_deg: tuple = (0.0, 90.0, 180.0, 270.0)
    index_time_s: float = 3.0
    clearance: float = 5.0
    safe_margin: float = 20.0

    def move_time(self, distance: float, speed: float | None = None) -> float:
        """Time (s) of a point-to-point move with a trapezoidal speed profile."""
        v = self.max_speed if speed is None else min(speed, self.max_speed)
        a = self.acceleration
        d = abs(float(distance))
        if d <= 0.0:
            return 0.0
        if d < v * v / a:
            return 2.0 * math.sqrt(d / a)
        return d / v + v / a

    def head_directions(self) -> list:
        """Every allowed head position as ``(tilt_deg, azimuth_deg, direction)``; tilt 0 appears once."""
        out = []
        for t in self.tilts_deg:
            for a in ((0.0,) if t == 0.0 else self.azimuths_deg):
                out.append((float(t), float(a), beam_direction(t, a)))
        return out


@dataclass(frozen=True)
class Table:
    """The measuring table: ``size`` (x, y) mm, its corner in machine coordinates, the margin kept free along
    its edges and the minimum gap between two parts."""

    size: tuple = (500.0, 360.0)
    origin: tuple = (350.0, 245.0, 0.0)
    edge_margin: float = 10.0
    min_gap: float = 10.0


def beam_direction(tilt_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit laser beam direction for a head tilted ``tilt_deg`` from vertical, looking toward ``azimuth_deg``."""
    t, a = math.radians(tilt_deg), math.radians(azimuth_deg)
    return np.array([math.sin(t) * math.cos(a), math.sin(t) * math.sin(a), -math.cos(t)])
