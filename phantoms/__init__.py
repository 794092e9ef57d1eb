"""Analytic phantoms rendered to masks, with ground-truth curvature (being built)."""
