"""core.diffusion: DDIM scheduler (diffusers), the per-level sampling loop with batched
classifier-free guidance, and local-action energy guidance (paper Eq. 4-5)."""
from .guidance import LocalActionGuide, energy, rho_at
from .sampler import GenerationCancelled, derive_seed, initial_noise, sample_level
from .scheduler import add_noise, make_scheduler, predict_x0

__all__ = ["LocalActionGuide", "energy", "rho_at", "GenerationCancelled", "derive_seed", "initial_noise",
           "sample_level", "add_noise", "make_scheduler", "predict_x0"]
