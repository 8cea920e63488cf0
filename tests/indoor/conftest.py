"""Fixtures for the indoor navigation case study. The first picture in a process costs seconds of
shader compilation (a minute on a crowded machine), so one sensor lives for the whole session and
every renderer test shares it; SAPIEN keeps its compiled pipelines while any scene lives."""

from __future__ import annotations

import pytest

from indoor_helpers import LAYOUT, SPECS, make_system


@pytest.fixture(scope="session")
def layout():
    from visreach.worlds.layout import load_layout

    return load_layout(LAYOUT)


@pytest.fixture(scope="session")
def sensor():
    from visreach.plugins.sensors.sapien_indoor import IndoorSensor, IndoorSensorConfig

    config = IndoorSensorConfig.model_validate({"layout": "layouts/office.yaml", "camera": {"width": 64, "height": 64}},
                                               context={"spec_dir": SPECS})
    s = IndoorSensor(config, make_system())
    yield s
    s.close()
