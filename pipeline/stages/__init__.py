"""One function per CLI stage: read artifacts, call the numerics, write artifacts."""
