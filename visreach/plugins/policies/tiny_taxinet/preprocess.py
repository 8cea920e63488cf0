"""TinyTaxiNet preprocessing (also the `torch-estimator` policy's `preprocess: tiny-taxinet`).

uint8 RGB images [B, H, W, 3] -> grayscale -> crop -> resize to 256x128 (width x height) -> each
16x16 block reduced to the mean of its 16 brightest pixels (an 8x16 image) -> re-centred to mean
0.5 per image -> clipped to [0, 1] -> [B, 128] float32, row by row.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from visreach.plugins.policies.estimator.pipeline import LUMA, Crop, check_crop, check_image_shape

if TYPE_CHECKING:
    import torch

SIZE = (256, 128)  # (width, height) after resizing
BLOCK = 16  # block side, pixels
BRIGHTEST = 16  # pixels averaged per block


def check_input(shape: tuple[int, ...], crop: Crop | None, what: str) -> None:
    """UserError unless images of `shape` ([B, H, W, C] or [B, H, W]) and the crop can be preprocessed."""
    shape = (*shape, 1) if len(shape) == 3 else tuple(shape)
    check_image_shape(shape, what)
    if crop is not None:
        check_crop(crop, shape[2], shape[1])


def preprocess(
    observations: "np.ndarray | torch.Tensor", crop: Crop | None = None, what: str = "tiny-taxinet", chunk: int = 8
) -> "torch.Tensor":
    """Images [B, H, W, 3] -> TinyTaxiNet features [B, 128] (float32), as the module docstring says.

    Vectorised over the batch (a numpy sort of each block's 256 pixels), in chunks of `chunk`
    images: eight images' float intermediates (about 1 MB each) stay in the core's cache, where 256
    images' went to memory and back at every step (0.17 against 0.39 ms an image on freshly rendered
    batches of 500, one core). Every step is per image, so the features do not depend on `chunk`.
    """
    import torch

    from visreach.plugins.policies.estimator.preprocess import resize

    if isinstance(observations, torch.Tensor):
        observations = observations.detach().cpu().numpy()
    arr = np.asarray(observations)
    if arr.ndim == 3:  # [B, H, W] grayscale
        arr = arr[..., None]
    check_input(arr.shape, crop, what)
    if crop is not None:
        left, top, right, bottom = crop
        arr = arr[:, top:bottom, left:right]
    scale = 1.0 / 255.0 if arr.dtype == np.uint8 else 1.0
    luma = (np.asarray(LUMA, dtype=np.float32) * np.float32(scale)).astype(np.float32)
    k = BLOCK
    width, height = SIZE
    rows, cols = height // k, width // k  # 8, 16
    keep = k * k - BRIGHTEST
    n = arr.shape[0]
    out = np.empty((n, rows * cols), dtype=np.float32)
    for start in range(0, n, chunk):
        x = arr[start : start + chunk]
        b = x.shape[0]
        if x.shape[-1] == 1:
            gray = x[..., 0].astype(np.float32) * np.float32(scale)
        else:  # a weighted sum of the channels: twice as fast as a matmul over a length-3 axis
            gray = x[..., 0] * luma[0]
            gray += x[..., 1] * luma[1]
            gray += x[..., 2] * luma[2]
        if gray.shape[1:] != (height, width):
            gray = resize(torch.from_numpy(np.ascontiguousarray(gray)), SIZE).numpy()
        blocks = gray.reshape(b, rows, k, cols, k).transpose(0, 1, 3, 2, 4).reshape(b, rows, cols, k * k)
        # A full sort of each block's 256 pixels beats np.partition on rendered images (0.11 against
        # 0.18 ms an image), and puts the brightest in a fixed order, so their mean is reproducible.
        small = np.sort(blocks, axis=-1)[..., keep:].mean(axis=-1, dtype=np.float32)
        small += np.float32(0.5) - small.mean(axis=(1, 2), keepdims=True, dtype=np.float32)
        np.clip(small, 0.0, 1.0, out=small)
        out[start : start + b] = small.reshape(b, rows * cols)
    return torch.from_numpy(out)


tiny_taxinet_features = preprocess  # the name the training script imports
