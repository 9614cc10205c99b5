"""core.diffusion"""
