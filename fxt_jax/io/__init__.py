"""Writing results (atomic, strict JSON, folders that appear whole) and host configuration."""
