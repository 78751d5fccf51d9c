"""Scans in and out: point-cloud files, meshes, and the virtual scanners that make test scans from a CAD."""
