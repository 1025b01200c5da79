"""Skeleton data: the record type, sources, gap handling, datasets and summaries."""
