"""lesioncurv.curvature (being built)."""
