"""Ground filters (placeholder, replaced below)."""
