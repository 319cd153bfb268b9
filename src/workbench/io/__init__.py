"""File formats and data sets (PCD, recordings, shared public data)."""
