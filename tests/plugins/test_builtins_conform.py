"""Every built-in plugin passes the conformance kit, as a third-party one must.

The SAPIEN and TinyTaxiNet cases are slow-ish (a renderer and a network in two processes): they
share one sensor and a handful of states.
"""

from pathlib import Path

import numpy as np
import pytest

from visreach.core.registry import build_registry
from visreach.plugins.dynamics.casadi import CasadiDynamics
from visreach.plugins.policies.state_feedback import StateFeedback
from visreach.plugins.sensors.state import StateSensor
from visreach.plugins.solvers.levelset import LevelSetSolver
from visreach.plugins.solvers.semilagrangian import SemiLagrangianSolver
from visreach.testing import (
    check_dynamics,
    check_policy,
    check_registered,
    check_sensor,
    check_set_source,
    check_solver,
    grid_states,
    make_problem,
    make_system,
)

ROOT = Path(__file__).resolve().parents[2]
SPECS = ROOT / "specs"

TAXI = make_system(
    states=("px", "py", "theta"), controls=("phi",), parameters={"v": 5.0, "L": 5.0}, spec_dir=SPECS,
    dynamics={"px": "v * sin(radians(theta))", "py": "v * cos(radians(theta))",
              "theta": "degrees(v / L * tan(radians(phi)))"},
)
STATES = grid_states({"px": (-10, 10), "py": (100, 200), "theta": (-30, 30)}, points=3)
POSES = np.array([[0.0, 110.0, 0.0], [3.0, 150.0, -10.0], [-6.0, 200.0, 12.0], [8.0, 120.0, 25.0]])

# kind, name -> the test below that checks it
COVERED = {
    ("sensors", "state"): "test_state_sensor",
    ("policies", "state-feedback"): "test_state_feedback",
    ("dynamics", "casadi"): "test_casadi",
    ("solvers", "levelset"): "test_levelset",
    ("solvers", "semi-lagrangian"): "test_semi_lagrangian",
    ("sensors", "sapien-runway"): "test_sapien_runway",
    ("policies", "tiny-taxinet"): "test_tiny_taxinet",
    ("policies", "torch-estimator"): "test_torch_estimator",
    ("sensors", "sapien-indoor"): "test_sapien_indoor",
    ("policies", "waypoint-nav"): "test_waypoint_nav",
    ("policies", "expert-waypoint"): "test_expert_waypoint",
    ("set_sources", "layout"): "test_layout_set_source",
    ("policies", "monitored"): "test_monitored",
}


def test_every_builtin_has_a_conformance_test():
    builtins = {(r.kind, r.name) for r in build_registry(entry_points=False)}
    missing = sorted(builtins - set(COVERED))
    assert not missing, (f"built-in plugins without a conformance test: {missing}; add one to "
                         "tests/plugins/test_builtins_conform.py (see docs/plugins.md, 'Testing with the kit')")
    for test in COVERED.values():
        assert test in globals()


@pytest.mark.parametrize("cls", [StateSensor, StateFeedback, CasadiDynamics, LevelSetSolver, SemiLagrangianSolver])
def test_builtins_are_registered_under_their_names(cls):
    check_registered(cls)


def test_state_sensor():
    check_sensor(StateSensor, {}, TAXI, STATES)
    pose_only = make_system(states=TAXI.states, controls=TAXI.controls, depends_on=("px", "theta"))
    check_sensor(StateSensor, {}, pose_only, STATES[:, [0, 2]], spawn=False)


def test_state_feedback():
    check_policy(StateFeedback, {"law": {"phi": "-0.74 * px - 0.44 * theta"}}, TAXI, STATES,
                 invalid=[{"law": {"phi": "px +"}}, {"law": {"steer": "px"}}, {"law": {}}, {"law": {"phi": "q"}}])


def test_casadi():
    controls = np.linspace(-20, 20, len(STATES))[:, None]
    check_dynamics(CasadiDynamics, {}, TAXI, STATES, controls, invalid=[{"anything": 1}])


@pytest.mark.parametrize("mode", ["brt", "brat"])
def test_levelset(mode):
    check_solver(LevelSetSolver, {"accuracy": "medium", "threads": 1}, problem=make_problem(mode, points=21),
                 invalid=[{"accuracy": "extreme"}, {"cfl": 2.0}], spawn=mode == "brt")


@pytest.mark.parametrize("mode", ["brt", "brat"])
def test_semi_lagrangian(mode):
    check_solver(SemiLagrangianSolver, {"cells": 4, "threads": 1}, problem=make_problem(mode, points=21),
                 invalid=[{"cells": 0}, {"substep": 2.0}, {"levels": "odd"}], spawn=mode == "brt")


@pytest.fixture(scope="module")
def runway():
    from visreach.plugins.sensors.sapien_runway import RunwaySensor

    config = {"camera": {"width": 128, "height": 64}}
    sensor = RunwaySensor(RunwaySensor.Config.model_validate(config), TAXI)
    yield RunwaySensor, config, sensor
    sensor.close()


@pytest.mark.slow
def test_sapien_runway(runway):
    cls, config, sensor = runway
    check_registered(cls)
    check_sensor(cls, config, TAXI, POSES, instance=sensor,
                 invalid=[{"time_of_day": 25}, {"pose": {"x": "py"}}, {"camera": {"width": 1}}])


@pytest.mark.slow
def test_tiny_taxinet(runway):
    from visreach.plugins.policies.tiny_taxinet import TinyTaxiNetPolicy

    check_registered(TinyTaxiNetPolicy)
    images = runway[2].observe(POSES)
    check_policy(TinyTaxiNetPolicy, {"weights": "models/tiny_taxinet.pt"}, TAXI, POSES, images,
                 invalid=[{"weights": "models/missing.pt"}, {"weights": "models/tiny_taxinet.pt", "gains": {"cte": 1},
                                                            "law": {"phi": "cte"}}])


def test_torch_estimator(tmp_path):
    import torch

    from visreach.plugins.policies.estimator import TorchEstimatorPolicy

    system = make_system(states=TAXI.states, controls=TAXI.controls, spec_dir=tmp_path)
    config = {"model": "net.pt", "estimates": ["cte", "he"], "law": {"phi": "-0.74 * cte - 0.44 * he"}}
    # Random float32 networks over states of order 100: some give outputs that cancel to near zero,
    # where batches of other sizes (other kernels) round differently; the batching check allows for
    # that rounding (relative to the outputs' scale) and nothing more (tests/plugins/test_kit.py).
    for seed in range(16):
        torch.manual_seed(seed)
        torch.jit.save(torch.jit.script(torch.nn.Linear(3, 2)), tmp_path / "net.pt")
        report = check_policy(TorchEstimatorPolicy, config, system, STATES, spawn=seed == 0,
                              invalid=[{**config, "estimates": ["px", "he"]}, {**config, "model": "missing.pt"}])
        assert "batching" in report.passed
        assert ("spawn" in report.passed) == (seed == 0)


NAV = make_system(states=("x", "y", "theta", "v", "omega"), controls=("a", "alpha"), spec_dir=SPECS,
                  depends_on=("x", "y", "theta"),
                  dynamics={"x": "v * cos(theta)", "y": "v * sin(theta)", "theta": "omega", "v": "a", "omega": "alpha"})
NAV_STATES = np.array([[8.0, 6.0, 0.0, 0.3, 0.0], [11.0, 9.0, 1.5, 0.0, 0.5],
                       [14.0, 12.0, -2.5, 0.6, -1.0], [9.5, 13.0, 3.0, 0.1, 1.1]])


@pytest.fixture(scope="module")
def office():
    from visreach.plugins.sensors.sapien_indoor import IndoorSensor

    config = {"layout": "layouts/office.yaml",
              "camera": {"width": 64, "height": 64, "fov_deg": 90, "mount_height": 0.8, "tilt_deg": 45}}
    sensor = IndoorSensor(IndoorSensor.Config.model_validate(config, context={"spec_dir": SPECS}), NAV)
    yield IndoorSensor, config, sensor
    sensor.close()


@pytest.mark.slow
def test_sapien_indoor(office):
    cls, config, sensor = office
    check_sensor(cls, config, NAV, NAV_STATES[:, :3], instance=sensor,
                 invalid=[{**config, "layout": "layouts/missing.yaml"}, {**config, "materials": {"nope": [1, 1, 1]}}])


@pytest.mark.slow
def test_waypoint_nav(office):
    from visreach.plugins.policies.waypoint_nav.policy import WaypointNavPolicy

    images = office[2].observe(NAV_STATES[:, :3])
    config = {"weights": "models/waypoint_nav.pt", "goal": [11.0, 9.5]}
    check_policy(WaypointNavPolicy, config, NAV, NAV_STATES, images,
                 invalid=[{**config, "states": {"v": "speed"}}, {**config, "weights": "models/missing.pt"}])


def test_expert_waypoint():
    from visreach.plugins.policies.waypoint_nav.expert_policy import ExpertWaypointPolicy

    config = {"layout": "layouts/office.yaml", "goal": [11.0, 9.5]}
    check_policy(ExpertWaypointPolicy, config, NAV, NAV_STATES, NAV_STATES[:, :3],
                 invalid=[{**config, "layout": "layouts/missing.yaml"}, {**config, "states": {"v": "speed"}}])


def test_layout_set_source():
    from visreach.plugins.sets.layout import LayoutObstacles
    from visreach.worlds.layout import load_layout

    config = {"layout": "layouts/office.yaml", "inflate": 0.18}
    check_set_source(LayoutObstacles, config, NAV, NAV_STATES,
                     invalid=[{"layout": "layouts/missing.yaml"}, {**config, "states": ["x", "q"]}])
    check_registered(LayoutObstacles)
    source = LayoutObstacles(LayoutObstacles.Config.model_validate(config, context={"spec_dir": SPECS}), NAV)
    expected = load_layout(SPECS / "layouts" / "office.yaml").signed_distance(NAV_STATES[:, :2]) - 0.18
    np.testing.assert_array_equal(source.level(NAV_STATES), expected)
    source.close()



def test_monitored(tmp_path):
    import torch

    from visreach.plugins.policies import monitor_net
    from visreach.plugins.policies.monitored import MonitoredPolicy

    check_registered(MonitoredPolicy)
    net = monitor_net.MonitorNet(3, 8)
    with torch.no_grad():
        net.body[-1].bias.fill_(0.0)
    monitor_net.save(tmp_path / "monitor.pt", net, (3,), "test", {})
    system = make_system(states=TAXI.states, controls=TAXI.controls, spec_dir=tmp_path)
    config = {"inner": {"type": "state-feedback", "config": {"law": {"phi": "-0.74 * px - 0.44 * theta"}}},
              "classifier": str(tmp_path / "monitor.pt"), "threshold": 0.5,
              "fallback": {"law": {"phi": "-1.5 * px - 0.8 * theta"}}}
    report = check_policy(MonitoredPolicy, config, system, STATES,
                          invalid=[{**config, "threshold": 2.0}, {**config, "classifier": "missing.pt"},
                                   {**config, "fallback": {"law": {"steer": "0"}}}])
    assert "spawn" in report.passed
