"""Visual speedometry: forward speed from road points tracked under a flat-ground model."""
