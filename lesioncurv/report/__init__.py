"""lesioncurv.report (being built)."""
