"""File formats and data sets (PCD, recordings, KITTI object frames, shared public data)."""
