"""Procedural generators that write datasets in the real datasets' formats."""
