"""Procedural articulated assets built from MJCF primitives, one module per object."""
