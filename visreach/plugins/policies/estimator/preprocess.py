"""Built-in preprocessing of observations (numpy arrays, as the sensor gives them) into the float32
tensor a network takes."""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F


from .pipeline import Crop, ImagePipeline, PreprocessName, check_crop, check_image_shape  # noqa: F401  (PreprocessName: its names)


def as_images(observations: np.ndarray | torch.Tensor, what: str) -> torch.Tensor:
    """[B, H, W, C] uint8 (0..255) or float (0..1) images -> float32 tensor [B, C, H, W] in 0..1."""
    x = torch.as_tensor(np.asarray(observations)) if not isinstance(observations, torch.Tensor) else observations
    if x.ndim == 3:  # [B, H, W] grayscale
        x = x.unsqueeze(-1)
    check_image_shape(tuple(x.shape), what)
    if x.dtype == torch.uint8:
        x = x.to(torch.float32) / 255.0
    else:
        x = x.to(torch.float32)
    return x.permute(0, 3, 1, 2)


def crop_images(x: torch.Tensor, crop: Crop | None) -> torch.Tensor:
    """Crop [B, C, H, W] to the box (left, top, right, bottom), in pixels, right/bottom exclusive."""
    if crop is None:
        return x
    check_crop(crop, x.shape[-1], x.shape[-2])
    left, top, right, bottom = crop
    return x[..., top:bottom, left:right]


def resize(gray: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """[B, H, W] -> [B, height, width], bilinear with antialiasing (as PIL's BILINEAR resize)."""
    width, height = size
    if gray.shape[-2:] == (height, width):
        return gray
    return F.interpolate(
        gray.unsqueeze(1), size=(height, width), mode="bilinear", align_corners=False, antialias=True
    )[:, 0]


def _none(observations, crop, what):
    x = observations if isinstance(observations, torch.Tensor) else torch.as_tensor(np.asarray(observations))
    return x.to(torch.float32)


def _image(observations, crop, what):
    return crop_images(as_images(observations, what), crop).contiguous()


def _tiny_taxinet(observations, crop, what):
    from visreach.plugins.policies.tiny_taxinet.preprocess import preprocess

    return preprocess(observations, crop, what)


Preprocess = Callable[[np.ndarray, "Crop | None", str], torch.Tensor]

PREPROCESSORS: dict[str, Preprocess] = {
    # the observation as float32, unchanged
    "none": _none,
    # images [B, H, W, C] (uint8 0..255 or float 0..1) -> float32 [B, C, H, W] in 0..1, cropped
    "image": _image,
    # TinyTaxiNet: grayscale, crop, 256x128, 16x16 blocks -> mean of 16 brightest, mean 0.5 -> [B, 128]
    "tiny-taxinet": _tiny_taxinet,
}


def preprocessor(spec: "str | ImagePipeline") -> Preprocess:
    """The function for a built-in preprocessing's name, or for a declared pipeline."""
    if isinstance(spec, ImagePipeline):
        return lambda observations, crop, what: spec(observations, what)
    return PREPROCESSORS[spec]


def describe(spec: "str | ImagePipeline") -> str:
    return "declared" if isinstance(spec, ImagePipeline) else spec
