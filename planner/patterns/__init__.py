"""Crease patterns (pipeline stage 1, input): the model, importers (SVG as Origami Simulator
draws it, FOLD, the built-in parametric patterns), noding of drawn strokes and loading by name.

Files a user brings are read here; files stringfold writes live in :mod:`..formats`.
"""
