"""Strings (pipeline stages 3-4): actuation points, candidate strings, actuation modes (eq. 16),
l0-sparse selection over time (eq. 5) and symmetry."""
