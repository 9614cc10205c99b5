"""GuidedMotion core: motion representation, data, semantic graph, models, diffusion, pipeline. Never imports bpy."""
__version__ = "0.1.0"
