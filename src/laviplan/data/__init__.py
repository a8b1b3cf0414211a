"""Datasets: readers, writers, converters and synthetic generators."""
