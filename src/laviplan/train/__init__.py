"""Training recipes: thin layers over trl's public API (sft, rft) and the diffusion loop."""
