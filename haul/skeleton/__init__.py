"""Skeleton models and the shared skeleton."""
