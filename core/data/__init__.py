"""core.data: the Bandai-Namco training set builder and the HumanML3D-layout loader.

The Bandai-Namco Research Motion Datasets are CC BY-NC 4.0 (Kobayashi et al. 2023,
arXiv 2306.08861); folders built from them carry that licence.
"""
__all__ = ["MotionTextDataset", "collate", "DatasetError"]


def __getattr__(name):
    # lazy: the builder's worker processes import core.data.* and need no torch
    if name in __all__:
        from . import dataset

        return getattr(dataset, name)
    raise AttributeError(f"module 'core.data' has no attribute {name!r}")
