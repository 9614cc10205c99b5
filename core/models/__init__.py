"""core.models: configs, VAEs, denoiser, the composed GuidedMotion model and its folder format."""
from .config import DenoiserConfig, GuidedMotionConfig, preset  # noqa: F401
from .vae import VAEConfig  # noqa: F401


def save_random_model(dir, preset="tiny", seed=0):
    """Write a random-weight model folder in the real format (see core.models.io)."""
    from .io import save_random_model as _save

    return _save(dir, preset=preset, seed=seed)
