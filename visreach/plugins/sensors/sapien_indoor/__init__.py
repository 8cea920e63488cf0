"""Built-in sensor plugin `sapien-indoor`: an office built from a layout file (see
`visreach.worlds.layout`) rendered with SAPIEN 3 from a ground robot's camera (the indoor
navigation case study). `config.py` has the options, `scene.py` what is drawn."""

from visreach.core.hookspecs import hookimpl

from .config import IndoorSensorConfig
from .sensor import IndoorSensor


@hookimpl
def register_sensors(register):
    register(IndoorSensor)


__all__ = ["IndoorSensor", "IndoorSensorConfig", "register_sensors"]
