"""What the SAPIEN sensors (`sapien-runway`, `sapien-indoor`) share: the sensor base class
(`sensor.py`), pose columns (`pose.py`), Vulkan-device errors (`device.py`), the strict config base
(`config.py`), scene building blocks (`meshes.py`: textures, quads, boxes, the camera, compositing),
camera geometry (`geometry.py`) and procedural texture noise (`textures.py`).

`meshes.py` imports SAPIEN; the others do not, so registering the sensors stays light.
"""

from .device import VULKAN_HELP, explained, is_no_device, no_device_error, start_scene
from .pose import PoseColumns, pose_columns, pose_of

__all__ = [
    "VULKAN_HELP",
    "PoseColumns",
    "explained",
    "is_no_device",
    "no_device_error",
    "pose_columns",
    "pose_of",
    "start_scene",
]
