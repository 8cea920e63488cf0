"""Image preprocessing a user declares in `torch-estimator`'s config, so that a network trained on
other images needs no Python: crop, resize, grayscale, channel order, scale, normalise, layout.

The steps run in that fixed order on images [B, H, W, C] (C = 3, or 1 for grayscale sensors; a
fourth, alpha, channel is dropped):

    preprocess:
      crop: [left, top, right, bottom]   # pixels of the sensor image, right/bottom exclusive
      resize: [width, height]            # bilinear with antialiasing
      grayscale: false                   # ITU-R 601 luma, one channel
      channels: rgb                      # or bgr (as OpenCV reads images)
      scale: 255                         # uint8 values are divided by it (1 keeps 0..255)
      mean: [0.485, 0.456, 0.406]        # then (x - mean) / std, one value or one per channel
      std: [0.229, 0.224, 0.225]
      layout: nchw                       # or nhwc
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from visreach.core.errors import UserError

LUMA = (0.299, 0.587, 0.114)  # ITU-R 601-2, as PIL's convert("L")
Crop = tuple[int, int, int, int]
PreprocessName = Literal["none", "image", "tiny-taxinet"]  # the built-in preprocessings


def check_crop(crop: Crop, w: int, h: int, where: str = "policy.config.crop") -> None:
    left, top, right, bottom = crop
    if not (0 <= left < right <= w and 0 <= top < bottom <= h):
        raise UserError(
            f"{where}: the crop box (left, top, right, bottom) = {tuple(crop)} does not fit in "
            f"the {w}x{h} (width x height) image of the sensor"
        )


def check_image_shape(shape: tuple[int, ...], what: str) -> None:
    if len(shape) != 4 or shape[-1] not in (1, 3, 4):
        raise UserError(
            f"{what}: expected images [B, H, W, 3] (or 1 or 4 channels), got an array of shape {tuple(shape)}"
        )


def valid_crop(crop):
    """Pydantic validator body: a crop box is (left, top, right, bottom) with left < right, top < bottom."""
    if crop is not None:
        left, top, right, bottom = crop
        if min(crop) < 0 or right <= left or bottom <= top:
            raise ValueError(
                f"a crop box is (left, top, right, bottom) in pixels with 0 <= left < right and "
                f"0 <= top < bottom, got {list(crop)}"
            )
    return crop


class ImagePipeline(BaseModel):
    """Declared image preprocessing (the module docstring gives the order of the steps)."""

    model_config = ConfigDict(extra="forbid")

    crop: Crop | None = Field(None, description="crop box (left, top, right, bottom) in pixels of the sensor image")
    resize: tuple[int, int] | None = Field(
        None, description="(width, height) to resize to, bilinear with antialiasing, after cropping"
    )
    grayscale: bool = Field(False, description="convert to one channel of ITU-R 601 luma")
    channels: Literal["rgb", "bgr"] = Field("rgb", description="channel order the network takes")
    scale: float = Field(255.0, gt=0, description="uint8 values are divided by this (255: 0..1; 1: 0..255)")
    mean: list[float] = Field([0.0], description="subtracted after scaling: one value, or one per channel")
    std: list[float] = Field([1.0], description="divides after the mean: one value, or one per channel")
    layout: Literal["nchw", "nhwc"] = Field("nchw", description="tensor layout the network takes")

    @field_validator("crop")
    @classmethod
    def _crop_box(cls, crop):
        return valid_crop(crop)

    @field_validator("resize")
    @classmethod
    def _size(cls, size):
        if size is not None and (size[0] < 1 or size[1] < 1):
            raise ValueError(f"resize is (width, height) in pixels, both at least 1, got {list(size)}")
        return size

    @model_validator(mode="after")
    def _normalise(self):
        for name in ("mean", "std"):
            values = getattr(self, name)
            if len(values) not in (1, 3) or (self.grayscale and len(values) != 1):
                raise ValueError(
                    f"{name} has {len(values)} values; give one, or one per channel "
                    f"({'1 with grayscale' if self.grayscale else '3 for rgb/bgr'})"
                )
            if not all(math.isfinite(v) for v in values):
                raise ValueError(f"{name} must be finite, got {values}")
        if any(s <= 0 for s in self.std):
            raise ValueError(f"std must be positive, got {self.std}")
        return self

    def output_shape(self, shape: tuple[int, ...]) -> tuple[int, ...]:
        """The shape one image of `shape` (H, W, C) becomes."""
        h, w = shape[0], shape[1]
        if self.crop is not None:
            left, top, right, bottom = self.crop
            h, w = bottom - top, right - left
        if self.resize is not None:
            w, h = self.resize
        c = 1 if self.grayscale or (len(shape) == 2 or shape[2] == 1) else 3
        return (c, h, w) if self.layout == "nchw" else (h, w, c)

    def __call__(self, observations, what: str = "torch-estimator"):
        """Images [B, H, W, C] (uint8, or float already scaled) -> float32 tensor the network takes."""
        import torch
        import torch.nn.functional as F

        x = torch.as_tensor(np.asarray(observations)) if not isinstance(observations, torch.Tensor) else observations
        if x.ndim == 3:
            x = x.unsqueeze(-1)
        if x.ndim != 4 or x.shape[-1] not in (1, 3, 4):
            raise UserError(f"{what}: the declared preprocessing takes images [B, H, W, 3] (or 1 or 4 channels), "
                            f"got an array of shape {tuple(x.shape)}")
        uint8 = x.dtype == torch.uint8
        if self.crop is not None:
            check_crop(self.crop, x.shape[2], x.shape[1], "policy.config.preprocess.crop")
            left, top, right, bottom = self.crop
            x = x[:, top:bottom, left:right]
        x = x[..., :3].to(torch.float32).permute(0, 3, 1, 2)  # [B, C, H, W]
        if self.resize is not None and tuple(x.shape[-2:]) != (self.resize[1], self.resize[0]):
            x = F.interpolate(x, size=(self.resize[1], self.resize[0]), mode="bilinear", align_corners=False,
                              antialias=True)
        if self.grayscale and x.shape[1] == 3:
            x = torch.tensordot(torch.tensor(LUMA, dtype=torch.float32), x, dims=([0], [1])).unsqueeze(1)
        if self.channels == "bgr" and x.shape[1] == 3:
            x = x.flip(1)
        if uint8:
            x = x / float(self.scale)
        c = x.shape[1]
        for name in ("mean", "std"):
            if len(getattr(self, name)) not in (1, c):
                raise UserError(f"policy.config.preprocess.{name}: {len(getattr(self, name))} values for images "
                                f"of {c} channel(s)")
        mean = torch.tensor(self.mean, dtype=torch.float32).view(1, -1, 1, 1)
        std = torch.tensor(self.std, dtype=torch.float32).view(1, -1, 1, 1)
        x = (x - mean) / std
        if self.layout == "nhwc":
            x = x.permute(0, 2, 3, 1)
        return x.contiguous()
