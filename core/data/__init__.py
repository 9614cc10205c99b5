"""core.data: the Bandai-Namco training set builder and the HumanML3D-layout loader.

The Bandai-Namco Research Motion Datasets are CC BY-NC 4.0 (Kobayashi et al. 2023,
arXiv 2306.08861); folders built from them carry that licence.
"""
from .dataset import DatasetError, MotionTextDataset, collate

__all__ = ["MotionTextDataset", "collate", "DatasetError"]
