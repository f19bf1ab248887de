"""Per-frame perception models, each behind a small interface with a registry (see pipeline)."""
