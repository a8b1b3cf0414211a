"""Synthetic datasets written in the real formats (ROADWork pathways, BEV scenes)."""
