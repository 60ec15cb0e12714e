"""Feature detection (grid FAST) and per-feature correlation-filter tracking."""
