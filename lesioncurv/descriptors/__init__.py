"""lesioncurv.descriptors (being built)."""
