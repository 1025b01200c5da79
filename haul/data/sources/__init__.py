"""Skeleton sources: one module per file-format family."""
