"""Models: VLM loading and the tiny offline builder (vlm.py), the diffusion head (diffusion.py)."""
