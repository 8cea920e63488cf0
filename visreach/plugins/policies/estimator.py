"""Estimator policies: a torch network estimates named quantities from the observation, then a
state-feedback law, written as spec expressions over those estimates, gives the controls.

`torch-estimator` runs a user's network, a TorchScript file (`torch.jit.save`) or an exported program
(`.pt2`, `torch.export.save`), so a user plugs in a network without writing Python. Built-in architectures (e.g. `tiny-taxinet`) subclass
`EstimatorPolicy` and supply their own network and preprocessing.

The estimates are returned as diagnostics (one value per state), for error heat maps.
"""

from __future__ import annotations

import logging
import pickle
import re
import warnings
from pathlib import Path
from typing import Callable, ClassVar, Literal, Mapping

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field, field_validator

from visreach.core.contracts import Action, Policy, System
from visreach.core.errors import UserError
from visreach.core.expr import BatchFunction
from visreach.core.hookspecs import hookimpl

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

# ---------------------------------------------------------------------------------------------
# Preprocessing: observations (numpy, as the sensor gives them) -> float32 network input tensor.
# ---------------------------------------------------------------------------------------------

Crop = tuple[int, int, int, int]

# ITU-R 601-2 luma, as PIL's convert("L").
LUMA = (0.299, 0.587, 0.114)

TINY_TAXINET_SIZE = (256, 128)  # (width, height) after resizing
TINY_TAXINET_BLOCK = 16  # block side, pixels
TINY_TAXINET_BRIGHTEST = 16  # pixels averaged per block


def _as_images(observations: np.ndarray | torch.Tensor, what: str) -> torch.Tensor:
    """[B, H, W, C] uint8 (0..255) or float (0..1) images -> float32 tensor [B, C, H, W] in 0..1."""
    x = torch.as_tensor(np.asarray(observations)) if not isinstance(observations, torch.Tensor) else observations
    if x.ndim == 3:  # [B, H, W] grayscale
        x = x.unsqueeze(-1)
    if x.ndim != 4 or x.shape[-1] not in (1, 3, 4):
        raise UserError(
            f"{what}: expected images [B, H, W, 3] (or 1 or 4 channels), got an array of shape {tuple(x.shape)}"
        )
    if x.dtype == torch.uint8:
        x = x.to(torch.float32) / 255.0
    else:
        x = x.to(torch.float32)
    return x.permute(0, 3, 1, 2)


def _check_crop(crop: Crop, w: int, h: int) -> None:
    left, top, right, bottom = crop
    if not (0 <= left < right <= w and 0 <= top < bottom <= h):
        raise UserError(
            f"policy.config.crop: the crop box (left, top, right, bottom) = {tuple(crop)} does not fit in "
            f"the {w}x{h} (width x height) image of the sensor"
        )


def _crop(x: torch.Tensor, crop: Crop | None, what: str) -> torch.Tensor:
    """Crop [B, C, H, W] to the box (left, top, right, bottom), in pixels, right/bottom exclusive."""
    if crop is None:
        return x
    _check_crop(crop, x.shape[-1], x.shape[-2])
    left, top, right, bottom = crop
    return x[..., top:bottom, left:right]


def _resize(gray: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """[B, H, W] -> [B, height, width], bilinear with antialiasing (as PIL's BILINEAR resize)."""
    width, height = size
    if gray.shape[-2:] == (height, width):
        return gray
    return F.interpolate(
        gray.unsqueeze(1), size=(height, width), mode="bilinear", align_corners=False, antialias=True
    )[:, 0]


def tiny_taxinet_features(
    observations: np.ndarray | torch.Tensor, crop: Crop | None = None, what: str = "tiny-taxinet", chunk: int = 256
) -> torch.Tensor:
    """TinyTaxiNet preprocessing: images [B, H, W, 3] -> features [B, 128] (float32).

    Grayscale, crop, resize to 256x128 (width x height), each 16x16 block reduced to the mean of its
    16 brightest pixels (an 8x16 image), re-centred to mean 0.5 per image, clipped to [0, 1],
    flattened row by row. Vectorised over the batch (numpy partition over each block's 256 pixels),
    in chunks of `chunk` images so memory stays bounded.
    """
    if isinstance(observations, torch.Tensor):
        observations = observations.detach().cpu().numpy()
    arr = np.asarray(observations)
    if arr.ndim == 3:  # [B, H, W] grayscale
        arr = arr[..., None]
    if arr.ndim != 4 or arr.shape[-1] not in (1, 3, 4):
        raise UserError(
            f"{what}: expected images [B, H, W, 3] (or 1 or 4 channels), got an array of shape {tuple(arr.shape)}"
        )
    if crop is not None:
        _check_crop(crop, arr.shape[2], arr.shape[1])
        left, top, right, bottom = crop
        arr = arr[:, top:bottom, left:right]
    scale = 1.0 / 255.0 if arr.dtype == np.uint8 else 1.0
    luma = (np.asarray(LUMA, dtype=np.float32) * np.float32(scale)).astype(np.float32)
    k = TINY_TAXINET_BLOCK
    width, height = TINY_TAXINET_SIZE
    rows, cols = height // k, width // k  # 8, 16
    keep = k * k - TINY_TAXINET_BRIGHTEST
    n = arr.shape[0]
    out = np.empty((n, rows * cols), dtype=np.float32)
    for start in range(0, n, chunk):
        x = arr[start : start + chunk]
        b = x.shape[0]
        if x.shape[-1] == 1:
            gray = x[..., 0].astype(np.float32) * np.float32(scale)
        else:
            gray = x[..., :3].astype(np.float32) @ luma  # [b, H, W]
        if gray.shape[1:] != (height, width):
            gray = _resize(torch.from_numpy(np.ascontiguousarray(gray)), TINY_TAXINET_SIZE).numpy()
        blocks = gray.reshape(b, rows, k, cols, k).transpose(0, 1, 3, 2, 4).reshape(b, rows, cols, k * k)
        small = np.partition(blocks, keep, axis=-1)[..., keep:].mean(axis=-1, dtype=np.float32)
        small += np.float32(0.5) - small.mean(axis=(1, 2), keepdims=True, dtype=np.float32)
        np.clip(small, 0.0, 1.0, out=small)
        out[start : start + b] = small.reshape(b, rows * cols)
    return torch.from_numpy(out)


def _none(observations, crop, what):
    x = observations if isinstance(observations, torch.Tensor) else torch.as_tensor(np.asarray(observations))
    return x.to(torch.float32)


def _image(observations, crop, what):
    return _crop(_as_images(observations, what), crop, what).contiguous()


Preprocess = Callable[[np.ndarray, "Crop | None", str], torch.Tensor]

PREPROCESSORS: dict[str, Preprocess] = {
    # the observation as float32, unchanged
    "none": _none,
    # images [B, H, W, C] (uint8 0..255 or float 0..1) -> float32 [B, C, H, W] in 0..1, cropped
    "image": _image,
    # TinyTaxiNet: grayscale, crop, 256x128, 16x16 blocks -> mean of 16 brightest, mean 0.5 -> [B, 128]
    "tiny-taxinet": tiny_taxinet_features,
}
PreprocessName = Literal["none", "image", "tiny-taxinet"]


# ---------------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------------


def resolve_path(path: str | Path, system: System) -> Path:
    p = Path(path).expanduser()
    return p if p.is_absolute() else Path(system.spec_dir) / p


def _existing_file(path: Path, what: str) -> Path:
    if not path.exists():
        raise UserError(f"{what} {path} does not exist")
    if not path.is_file():
        raise UserError(f"{what} {path} is not a file")
    return path


def _device(name: str) -> torch.device:
    try:
        device = torch.device(name)
        torch.empty(0, device=device)
    except (RuntimeError, AssertionError, ValueError) as exc:
        raise UserError(f"the torch device {name!r} is not usable here: {exc}") from None
    return device


def load_model(path: Path, device: torch.device) -> torch.nn.Module:
    """A user's network from `path`: TorchScript (torch.jit.save), or an exported program
    (torch.export.save, a `.pt2` file, exported with a dynamic batch dimension). Every failure is a
    UserError naming the file."""
    _existing_file(path, "policy.config.model: the model file")
    if path.suffix == ".pt2":
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                logging.getLogger("torch.export").disabled = True
                try:
                    program = torch.export.load(str(path))
                finally:
                    logging.getLogger("torch.export").disabled = False
            return program.module().to(device)
        except Exception as exc:
            raise UserError(
                f"policy.config.model: the model file {path} is not an exported program ({_first_line(exc)}); save one with "
                "torch.export.save(torch.export.export(net, (example,), dynamic_shapes=...), path)"
            ) from None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch 2.13 marks TorchScript deprecated; it still loads
            model = torch.jit.load(str(path), map_location=device)
    except Exception as exc:  # torch raises RuntimeError, ValueError, zip errors, ... for bad files
        raise UserError(
            f"policy.config.model: the model file {path} is not a TorchScript network ({_first_line(exc)}); save one with "
            "torch.jit.save(torch.jit.script(net), path), or an exported program as a .pt2 file "
            "(a state_dict needs a built-in architecture, such as the tiny-taxinet policy's)"
        ) from None
    model.eval()
    return model


def _first_line(exc: Exception, limit: int = 160) -> str:
    text = str(exc).strip()
    first = text.splitlines()[0] if text else ""
    if len(first) > limit:
        first = first[: limit - 3] + "..."
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


def load_state_dict(path: Path, module: torch.nn.Module, what: str = "the weights file") -> torch.nn.Module:
    """Load a state_dict file (torch.save(net.state_dict())) into `module`, with weights_only=True.

    A missing, corrupt or mismatched file (other keys, other shapes, not a state_dict, non-finite
    values) is a UserError that names the file and what is wrong.
    """
    _existing_file(path, what)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. torch's note on foreign pickle protocols
            state = torch.load(str(path), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        raise UserError(
            f"{what} {path} cannot be read as torch weights: it holds objects other than tensors, "
            "which are refused (weights are read with weights_only=True, so a weights file can run no "
            "code); save a plain state_dict with torch.save(net.state_dict(), path)"
        ) from None
    except Exception as exc:  # RuntimeError, EOFError, IndexError, zipfile errors, ...
        raise UserError(
            f"{what} {path} cannot be read as torch weights: it is corrupt or was not written by "
            f"torch.save ({_first_line(exc)}); it must be a state_dict saved with torch.save(net.state_dict(), path)"
        ) from None
    if isinstance(state, Mapping) and "state_dict" in state and isinstance(state["state_dict"], Mapping):
        state = state["state_dict"]
    if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise UserError(
            f"{what} {path} holds a {type(state).__name__}, not a state_dict (a mapping of names to "
            "tensors saved with torch.save(net.state_dict(), path))"
        )
    expected = module.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    problems = []
    if missing:
        problems.append("missing " + ", ".join(missing))
    if unexpected:
        problems.append("unexpected " + ", ".join(map(str, unexpected)))
    for k, v in expected.items():
        if k in state and tuple(state[k].shape) != tuple(v.shape):
            problems.append(f"{k} has shape {list(state[k].shape)}, expected {list(v.shape)}")
    if problems:
        raise UserError(
            f"{what} {path} does not match the {type(module).__name__} architecture: " + "; ".join(problems)
        )
    bad = [k for k in expected if state[k].is_floating_point() and not torch.isfinite(state[k]).all()]
    if bad:
        raise UserError(f"{what} {path} has non-finite values (NaN or inf) in " + ", ".join(bad))
    module.load_state_dict({k: state[k].to(expected[k].dtype) for k in expected})
    module.eval()
    return module


# ---------------------------------------------------------------------------------------------
# Policies
# ---------------------------------------------------------------------------------------------


class _Base(BaseModel):
    model_config = ConfigDict(extra="forbid")

    crop: Crop | None = Field(
        None,
        description="crop box (left, top, right, bottom) in pixels of the sensor image, right/bottom "
        "exclusive; applied before resizing (image and tiny-taxinet preprocessing). Default: the whole image",
    )
    batch_size: int = Field(4096, gt=0, description="observations run through the network at once")
    device: str = Field("cpu", description="torch device, e.g. cpu or cuda:0")
    threads: int | None = Field(
        None, gt=0, description="torch intra-op threads in this process (torch.set_num_threads); default: leave as is"
    )

    @field_validator("crop")
    @classmethod
    def _crop_box(cls, crop):
        if crop is not None:
            left, top, right, bottom = crop
            if min(crop) < 0 or right <= left or bottom <= top:
                raise ValueError(
                    f"a crop box is (left, top, right, bottom) in pixels with 0 <= left < right and "
                    f"0 <= top < bottom, got {list(crop)}"
                )
        return crop


class EstimatorPolicy(Policy):
    """Network estimates from observations, then controls = law(estimates, states, parameters).

    `encode` runs the preprocessing and the network once per rendered image and gives the estimates
    [B, E]; `act` evaluates the law on the estimates and the true states, and returns the estimates
    as diagnostics. Subclasses supply `load_network`, `preprocess_of`, `estimates_of` and `law_of`
    (classmethods of the config, so `check` can validate a spec without building the policy).
    """

    diagnostics: ClassVar[tuple[str, ...]] = ()

    # -- what a subclass supplies ------------------------------------------------------------

    @classmethod
    def load_network(cls, config, system: System) -> tuple[torch.nn.Module, str]:
        """(network, the file it came from) -- raise UserError naming the file if it is bad."""
        raise NotImplementedError

    @classmethod
    def preprocess_of(cls, config) -> str:
        return config.preprocess

    @classmethod
    def estimates_of(cls, config) -> tuple[str, ...]:
        return tuple(config.estimates)

    @classmethod
    def law_of(cls, config, system: System) -> Mapping[str, object]:
        return dict(config.law)

    @classmethod
    def diagnostics_for(cls, config) -> tuple[str, ...]:
        """The diagnostics this config gives: the estimate names."""
        return cls.estimates_of(config)

    # -- validation --------------------------------------------------------------------------

    @classmethod
    def compile(cls, config, system: System) -> BatchFunction:
        """The law over (estimates..., states...) with the parameters folded in; UserError if bad."""
        estimates = cls.estimates_of(config)
        law = cls.law_of(config, system)
        where = "policy.config.estimates"
        for e in estimates:
            if not _NAME.match(e):
                raise UserError(f"{where}: the estimate name {e!r} is not a valid name")
        if len(set(estimates)) != len(estimates):
            raise UserError(f"{where}: the estimate names {list(estimates)} repeat a name")
        for e in estimates:
            if e in system.states:
                raise UserError(
                    f"{where}: the estimate {e!r} has the name of a state; name estimates apart from "
                    f"the states ({', '.join(system.states)}) so the law can tell them apart"
                )
            if e in system.parameters:
                raise UserError(f"{where}: the estimate {e!r} has the name of a parameter")
        if cls.preprocess_of(config) == "none" and config.crop is not None:
            raise UserError("policy.config.crop: crop needs an image preprocessing (image or tiny-taxinet), not 'none'")
        unknown = [c for c in law if c not in system.controls]
        if unknown:
            raise UserError(
                f"policy.config.law: {', '.join(map(repr, unknown))} "
                f"{'is not a control' if len(unknown) == 1 else 'are not controls'} of the system "
                f"(controls: {', '.join(system.controls) or 'none'})"
            )
        missing = [c for c in system.controls if c not in law]
        if missing:
            raise UserError(
                f"policy.config.law: no expression for the control{'s' if len(missing) > 1 else ''} "
                f"{', '.join(map(repr, missing))} (the law needs one expression per control: "
                f"{', '.join(system.controls)})"
            )
        return BatchFunction(
            [law[c] for c in system.controls],
            inputs=list(estimates) + list(system.states),
            parameters=system.parameters,
            where=[f"policy.config.law.{c}" for c in system.controls],
        )

    @classmethod
    def check(cls, config, system: System) -> None:
        cls.compile(config, system)
        _device(config.device)
        cls.load_network(config, system)

    # -- building ------------------------------------------------------------------------------

    def __init__(self, config, system: System):
        super().__init__(config, system)
        self.law = self.compile(config, system)
        if getattr(config, "threads", None):
            torch.set_num_threads(int(config.threads))
        self.device = _device(config.device)
        network, self.source = self.load_network(config, system)  # source: the file, named in errors
        self.network = network.to(self.device)
        try:
            self.network.eval()
        except NotImplementedError:  # exported programs' modules have no train/eval modes
            pass
        self.preprocess_name = self.preprocess_of(config)
        self.preprocess = PREPROCESSORS[self.preprocess_name]
        self.crop = tuple(config.crop) if config.crop is not None else None
        self.estimates = self.estimates_of(config)
        # The estimate names are this policy's diagnostics (the instance's; see diagnostics_for).
        self.diagnostics = self.estimates

    # -- running ---------------------------------------------------------------------------

    @torch.inference_mode()
    def encode(self, observations: np.ndarray) -> np.ndarray:
        """observations [B, ...] -> estimates [B, len(estimates)] (float64), once per image."""
        n = len(observations)
        out = np.empty((n, len(self.estimates)), dtype=np.float64)
        bs = int(self.config.batch_size)
        for start in range(0, n, bs):
            chunk = observations[start : start + bs]
            x = self.preprocess(chunk, self.crop, self.name).to(self.device)
            try:
                y = self.network(x)
            except Exception as exc:
                first = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
                raise UserError(
                    f"{self.name}: the network from {self.source} failed on input of shape "
                    f"{list(x.shape)} ({self.preprocess_name} preprocessing): {first}"
                ) from None
            if isinstance(y, (tuple, list)) and len(y) == 1:
                y = y[0]
            if not isinstance(y, torch.Tensor):
                raise UserError(
                    f"{self.name}: the network from {self.source} returned a {type(y).__name__}, not a tensor"
                )
            if y.ndim == 1 and len(self.estimates) == 1:
                y = y[:, None]
            if y.ndim != 2 or y.shape != (x.shape[0], len(self.estimates)):
                raise UserError(
                    f"{self.name}: the network from {self.source} returned shape {list(y.shape)} for "
                    f"{x.shape[0]} observations; expected [{x.shape[0]}, {len(self.estimates)}] for the "
                    f"estimates {list(self.estimates)}"
                )
            out[start : start + x.shape[0]] = y.detach().to("cpu", torch.float64).numpy()
        return out

    estimate = encode

    def act(self, features: np.ndarray, states: np.ndarray) -> Action:
        """features: the estimates from `encode` [B, E]; states [B, n] -> controls [B, m]."""
        est = np.asarray(features, dtype=np.float64)
        states = np.asarray(states, dtype=np.float64)
        if est.ndim != 2 or est.shape[1] != len(self.estimates):
            raise ValueError(
                f"{self.name}: act takes the estimates from encode [B, {len(self.estimates)}], got {est.shape}"
            )
        if states.ndim != 2 or states.shape != (est.shape[0], len(self.system.states)):
            raise ValueError(f"expected states [{est.shape[0]}, {len(self.system.states)}], got {states.shape}")
        controls = self.law(np.concatenate([est, states], axis=1))
        diagnostics = {name: est[:, i].copy() for i, name in enumerate(self.estimates)}
        return Action(controls=controls, diagnostics=diagnostics)

    def run(self, observations: np.ndarray, states: np.ndarray) -> Action:
        """encode then act: observations [B, ...] and states [B, n] -> Action."""
        return self.act(self.encode(observations), states)


class TorchEstimatorConfig(_Base):
    model: str = Field(
        ...,
        description="the network: a TorchScript file (torch.jit.save), or an exported program (.pt2, "
        "torch.export.save, with a dynamic batch dimension); relative to the spec's folder",
    )
    preprocess: PreprocessName = Field(
        "none",
        description="built-in preprocessing of the observation: none (float32 as is), image "
        "([B,H,W,C] -> [B,C,H,W] in 0..1), tiny-taxinet ([B,128] TinyTaxiNet features)",
    )
    estimates: list[str] = Field(..., min_length=1, description="names of the network's outputs, in order")
    law: dict[str, str | float] = Field(
        ..., description="one expression per control, over the estimates, the states and the parameters"
    )


class TorchEstimatorPolicy(EstimatorPolicy):
    """A user's TorchScript network estimates named quantities; a spec-expression law gives the controls."""

    name = "torch-estimator"
    Config = TorchEstimatorConfig

    @classmethod
    def load_network(cls, config: TorchEstimatorConfig, system: System):
        path = resolve_path(config.model, system)
        return load_model(path, _device(config.device)), str(path)


@hookimpl
def register_policies(register):
    register(TorchEstimatorPolicy)


__all__ = [
    "EstimatorPolicy",
    "PREPROCESSORS",
    "TorchEstimatorPolicy",
    "TorchEstimatorConfig",
    "load_state_dict",
    "load_model",
    "resolve_path",
    "tiny_taxinet_features",
]
