"""Built-in sensor plugin `sapien-runway`: a procedural runway rendered with SAPIEN 3 from a camera on
the aircraft's right wing (the TaxiNet case study). See `sensor.py` for the contract, `config.py` for
the options and conventions, `scene.py` for what is in the scene, `lighting.py` for time of day."""

from visreach.core.hookspecs import hookimpl

from .sensor import RunwaySensor


@hookimpl
def register_sensors(register):
    register(RunwaySensor)


__all__ = ["RunwaySensor", "register_sensors"]
