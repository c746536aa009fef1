"""Shipped scene files (package data; see taichi_mps.scene.catalog)."""
