"""lesioncurv.batch (being built)."""
