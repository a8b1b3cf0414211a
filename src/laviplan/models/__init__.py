"""Models: HF vision-language models (loading, LoRA, tiny offline builder) and the diffusion head."""
