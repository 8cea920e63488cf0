"""Grids and helpers shared by the mitigation tests."""

from pathlib import Path

SPECS = Path(__file__).resolve().parents[2] / "specs"
IDEAL_GRID = ["system.states.px.points=21", "system.states.py.points=5", "system.states.theta.points=21",
              "analysis.sampling.mode=uniform"]
# The camera run: 7 x 3 x 7 = 147 renders for the field, a 21 x 5 x 21 solve.
CAMERA_GRID = IDEAL_GRID + ["analysis.sample_points.px=7", "analysis.sample_points.py=3",
                            "analysis.sample_points.theta=7"]


def quiet(_msg):
    pass


# The 4-D taxi of the fallback tests: TaxiNet's dynamics with the speed a state (v' = a while v > 0), a
# state sensor. A str.format fragment: its braces are doubled.
TAXI_4D = """\
system:
  states:
    px:    {{range: [-11, 11], points: 23}}
    py:    {{range: [100, 250], points: 3}}
    theta: {{range: [-30, 30], points: 21}}
    v:     {{range: [0, 5], points: 6}}
  controls: {{phi: {{}}, a: {{}}}}
  parameters: {{L: 5.0}}
  dynamics:
    px:    v * sin(radians(theta))
    py:    v * cos(radians(theta))
    theta: degrees(v / L * tan(radians(phi)))
    v:     a * (v > 0)
sensor: {{type: state}}
"""
# steers too weakly to recover from a large heading towards the edge; holds 5 m/s
WEAK = '{type: state-feedback, config: {law: {phi: "-0.2 * px - 0.1 * theta", a: "2 * (5 - v)"}}}'


def px_monitor(path, edge: float, gain: float, bias: float = -2.0):
    """A real MonitorNet set by hand: score = sigmoid(gain * (relu(px - edge) + relu(-px - edge)) + bias),
    so what it fires on is known exactly."""
    import torch

    from visreach.plugins.policies import monitor_net

    net = monitor_net.MonitorNet(4, 4)
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        net.body[0].weight[0, 0], net.body[0].bias[0] = 1.0, -edge   # relu(px - edge)
        net.body[0].weight[1, 0], net.body[0].bias[1] = -1.0, -edge  # relu(-px - edge)
        net.body[2].weight[0, :2] = 1.0
        net.body[4].weight[0, 0], net.body[4].bias[0] = gain, bias
    monitor_net.save(path, net, (4,), "hand-set", {})
    return path
