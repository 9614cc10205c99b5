"""core.train: training stages (VAE per level, diffusion) and their shared checkpoint helpers.

Run as `python -m core.train vae|diffusion|export ...`; see configs/README.md for the recipe."""
