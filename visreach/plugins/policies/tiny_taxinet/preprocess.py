"""TinyTaxiNet preprocessing (shared with the `torch-estimator` policy's `preprocess: tiny-taxinet`).

uint8 RGB images [B, H, W, 3] -> grayscale -> crop -> resize to 256x128 (width x height) -> each
16x16 block reduced to the mean of its 16 brightest pixels (an 8x16 image) -> re-centred to mean
0.5 per image -> clipped to [0, 1] -> [B, 128] float32, row by row. Vectorised in torch (topk over
the 256 pixels of each block), no loop over images.
"""

from visreach.plugins.policies.estimator import (
    LUMA,
    TINY_TAXINET_BLOCK,
    TINY_TAXINET_BRIGHTEST,
    TINY_TAXINET_SIZE,
    tiny_taxinet_features,
)

preprocess = tiny_taxinet_features

__all__ = [
    "LUMA",
    "TINY_TAXINET_BLOCK",
    "TINY_TAXINET_BRIGHTEST",
    "TINY_TAXINET_SIZE",
    "preprocess",
    "tiny_taxinet_features",
]
