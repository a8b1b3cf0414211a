"""Datasets: real formats read as-is (ROADWork, CODA-LM, BEV scenes) and synthetic generators."""
