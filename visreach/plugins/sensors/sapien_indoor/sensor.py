"""The `sapien-indoor` sensor: RGB images from a robot's camera in an office built from a layout."""

from __future__ import annotations

from visreach.core.contracts import System
from visreach.core.errors import UserError
from visreach.worlds.layout import load_layout, part_label

from ..sapien_common.sensor import SapienSensor
from .config import IndoorSensorConfig


class IndoorSensor(SapienSensor):
    """RGB images [B, H, W, 3] uint8 from a camera on a ground robot in an office.

    States arrive as [B, k] over `system.depends_on`; the pose columns are looked up by name
    (`pose.x`, `pose.y`, `pose.heading`, default x, y, theta; theta counter-clockwise from +x, rad).
    Other columns are ignored, so the sensor should depend only on (x, y, theta). The scene is built
    from `layout` once, on construction; the same pose always gives the same image.
    """

    name = "sapien-indoor"
    renders = True
    Config = IndoorSensorConfig

    @classmethod
    def check(cls, config: IndoorSensorConfig, system: System) -> None:
        super().check(config, system)
        layout = load_layout(config.layout)
        unknown = [m for m in config.materials if m not in layout.materials]
        if unknown:
            raise UserError(f"sensor.config.materials: the layout {config.layout} has no materials {unknown}")
        names = set(layout.part_names)
        kinds = {part_label(n) for n in names}
        for key in config.widen:
            if key not in names and key not in kinds:
                import difflib

                near = difflib.get_close_matches(key, sorted(kinds | names), n=3, cutoff=0.5)
                raise UserError(f"sensor.config.widen: the layout {config.layout} has no part or kind of part {key!r}"
                                + (f" (did you mean {', '.join(map(repr, near))}?)" if near else
                                   f"; kinds: {', '.join(sorted(kinds - {''}))}"))

    def __init__(self, config: IndoorSensorConfig, system: System):
        self.layout = load_layout(config.layout)
        super().__init__(config, system)

    def build_scene(self, parts: bool = False):
        from .scene import IndoorScene

        return IndoorScene(self.layout, self.config, parts=parts)
