"""Time of day -> sun direction, colour and intensity, ambient light, sky colours, night lights.

A simple solar model (latitude 35 N, declination +10 deg, local solar time): the sun rises about
05:40 and sets about 18:20, is 42 deg high at 09:00 and 28 deg below the horizon at 21:00. Colours are
linear RGB (the renderer gamma-encodes its output); sky colours are display (sRGB) values, since the
sky is composited after rendering.

World frame of the scene: X = downtrack (+py), Y = left of the centreline (-px), Z = up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LATITUDE_DEG = 35.0
DECLINATION_DEG = 10.0


@dataclass(frozen=True)
class Lighting:
    sun_elevation_deg: float
    sun_direction: tuple[float, float, float]  # direction the light travels (towards the ground), world
    sun_color: tuple[float, float, float]  # linear RGB irradiance; 0 when the sun is down
    ambient: tuple[float, float, float]  # linear RGB
    sky_zenith: tuple[float, float, float]  # sRGB in [0, 1]
    sky_horizon: tuple[float, float, float]  # sRGB in [0, 1]
    darkness: float  # 0 in daylight, 1 at night
    edge_light_emission: tuple[float, float, float]  # linear RGB emission of the runway edge lights
    taxi_light: tuple[float, float, float]  # linear RGB intensity of the aircraft's taxi light (0 by day)


def _smoothstep(e0: float, e1: float, x: float) -> float:
    t = min(max((x - e0) / (e1 - e0), 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


def _mix(a, b, t: float) -> tuple[float, float, float]:
    return tuple(float(x + (y - x) * t) for x, y in zip(a, b))


def _scale(a, s: float) -> tuple[float, float, float]:
    return tuple(float(x * s) for x in a)


def sun_position(time_of_day: float) -> tuple[float, np.ndarray]:
    """Elevation (deg) and unit vector towards the sun in east-north-up coordinates."""
    h = math.radians(15.0 * (time_of_day - 12.0))  # hour angle
    phi = math.radians(LATITUDE_DEG)
    dec = math.radians(DECLINATION_DEG)
    east = -math.cos(dec) * math.sin(h)
    north = math.cos(phi) * math.sin(dec) - math.sin(phi) * math.cos(dec) * math.cos(h)
    up = math.sin(phi) * math.sin(dec) + math.cos(phi) * math.cos(dec) * math.cos(h)
    v = np.array([east, north, up])
    v /= np.linalg.norm(v)
    return math.degrees(math.asin(max(-1.0, min(1.0, v[2])))), v


def enu_to_world(v_enu: np.ndarray, runway_heading_deg: float) -> np.ndarray:
    """East-north-up -> scene world (X downtrack, Y left, Z up) for a runway whose +py points
    `runway_heading_deg` clockwise from north."""
    psi = math.radians(runway_heading_deg)
    forward = np.array([math.sin(psi), math.cos(psi)])  # downtrack in (east, north)
    left = np.array([-math.cos(psi), math.sin(psi)])
    return np.array([v_enu[:2] @ forward, v_enu[:2] @ left, v_enu[2]])


DAY_SUN = (3.6, 3.45, 3.2)
LOW_SUN = (2.4, 1.35, 0.6)
DAY_AMBIENT = (0.42, 0.47, 0.56)
TWILIGHT_AMBIENT = (0.12, 0.1, 0.12)
NIGHT_AMBIENT = (0.012, 0.014, 0.022)

DAY_ZENITH = (0.28, 0.48, 0.82)
DAY_HORIZON = (0.72, 0.82, 0.93)
DUSK_ZENITH = (0.18, 0.22, 0.42)
DUSK_HORIZON = (0.95, 0.6, 0.35)
NIGHT_ZENITH = (0.01, 0.012, 0.03)
NIGHT_HORIZON = (0.035, 0.04, 0.07)

EDGE_LIGHT = (6.0, 5.0, 2.6)
TAXI_LIGHT = (420.0, 400.0, 360.0)


def lighting_for(time_of_day: float, runway_heading_deg: float = 0.0) -> Lighting:
    elev, v = sun_position(time_of_day)
    towards_sun = enu_to_world(v, runway_heading_deg)
    # keep the light travelling downwards so the ground is lit from above even at a low sun
    towards_sun[2] = max(towards_sun[2], 0.05)
    towards_sun /= np.linalg.norm(towards_sun)
    direction = tuple(float(x) for x in -towards_sun)

    sun_up = _smoothstep(-1.0, 12.0, elev)  # fades in over dawn
    warmth = _smoothstep(0.0, 30.0, elev)  # 0: low orange sun, 1: white
    sun_color = _scale(_mix(LOW_SUN, DAY_SUN, warmth), sun_up)

    day = _smoothstep(-12.0, 20.0, elev)  # sky brightness from astronomical dusk to day
    dusk = _smoothstep(-8.0, 2.0, elev) * (1.0 - _smoothstep(2.0, 20.0, elev))  # peaks near sunrise/sunset
    ambient = _mix(NIGHT_AMBIENT, TWILIGHT_AMBIENT, _smoothstep(-12.0, 0.0, elev))
    ambient = _mix(ambient, DAY_AMBIENT, _smoothstep(0.0, 20.0, elev))

    zenith = _mix(NIGHT_ZENITH, DAY_ZENITH, day)
    horizon = _mix(NIGHT_HORIZON, DAY_HORIZON, day)
    zenith = _mix(zenith, DUSK_ZENITH, 0.5 * dusk)
    horizon = _mix(horizon, DUSK_HORIZON, 0.7 * dusk)

    darkness = 1.0 - _smoothstep(-10.0, 3.0, elev)
    return Lighting(
        sun_elevation_deg=float(elev),
        sun_direction=direction,
        sun_color=sun_color,
        ambient=ambient,
        sky_zenith=zenith,
        sky_horizon=horizon,
        darkness=float(darkness),
        edge_light_emission=_scale(EDGE_LIGHT, darkness),
        taxi_light=_scale(TAXI_LIGHT, darkness),
    )
