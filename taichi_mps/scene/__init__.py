"""Scenes: the schema of a scene file, loading and ``--set``, the shipped-scene catalog,
geometry, building particles and probes."""
