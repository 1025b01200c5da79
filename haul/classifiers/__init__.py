"""Classifiers that label representation vectors."""
