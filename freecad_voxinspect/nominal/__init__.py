"""The nominal geometry as plain data (faces, surfaces, tessellations) and sampling it into points."""
