"""Procedural generators of the embedded synthetic datasets."""
