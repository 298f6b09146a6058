"""Crease-conforming triangle meshes of the flat sheet (pipeline stage 1, paper section 6.3)."""
