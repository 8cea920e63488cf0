"""Telling a missing Vulkan device from the SAPIEN sensors' other failures, and starting a scene."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Callable, TypeVar

from visreach.core.errors import UserError

VULKAN_HELP = (
    "the {sensor} sensor needs a Vulkan device to render with SAPIEN, and none was found ({why}). "
    "On a machine without a GPU, install Mesa's lavapipe CPU driver, version 23 or newer: on Debian 12, "
    "`apt-get install -t bookworm-backports mesa-vulkan-drivers` (enable bookworm-backports first; "
    "Debian 12's own Mesa 22.3 is rejected); elsewhere install your GPU's Vulkan driver or a recent "
    "mesa-vulkan-drivers. Check that VK_ICD_FILENAMES, if set, names an existing ICD file."
)

_NO_DEVICE_SIGNS = (
    "rendering device",  # SAPIEN: "failed to find a rendering device"
    "initializationfailed",
    "incompatibledriver",
    "vkcreateinstance",
    "libvulkan",
    "vulkan library",
    "no vulkan",
)


def is_no_device(err: BaseException) -> bool:
    text = str(err).lower().replace(" ", "")
    return any(s.replace(" ", "") in text for s in _NO_DEVICE_SIGNS)


def no_device_error(sensor: str, err: BaseException) -> UserError:
    return UserError(VULKAN_HELP.format(sensor=sensor, why=str(err).strip() or type(err).__name__))


@contextmanager
def explained(sensor: str):
    """Turn a missing-Vulkan-device RuntimeError inside the block into the UserError that says what to install."""
    try:
        yield
    except RuntimeError as e:
        if is_no_device(e):
            raise no_device_error(sensor, e) from None
        raise


Scene = TypeVar("Scene")


def start_scene(sensor: str, build: Callable[[], Scene]) -> Scene:
    """`build()`, with SAPIEN missing or no Vulkan device reported as a UserError for `sensor`."""
    try:
        import sapien  # noqa: F401  (import errors here are installation problems, not Vulkan)
    except ImportError as e:  # pragma: no cover - sapien is a dependency
        raise UserError(f"{sensor}: SAPIEN is not importable ({e}); `pip install sapien>=3.0`") from None
    with explained(sensor):
        return build()
