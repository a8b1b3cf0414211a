"""Evaluation: ROADWork ADE/FDE, NAVSIM-style PDMS, advice accuracy."""
