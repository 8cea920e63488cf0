"""The waypoint network's shape, without torch: sizes, outputs and the state_dict's names and shapes
(what `validate` checks a weights file against; tests/indoor/test_policy.py holds it to `network.py`)."""

from __future__ import annotations

FEATURES = 64
EXTRA = 6  # goal_x / 5, goal_y / 5, cos(bearing), sin(bearing), v / v_max, omega / omega_max
OUTPUTS = ("wp_x", "wp_y", "wp_theta")
CONVS = ((3, 12, 5), (12, 24, 3), (24, 32, 3), (32, 32, 3))  # (in, out, kernel) of the encoder's convolutions
HEAD = (FEATURES + EXTRA, 96, 64, 3)


def state_shapes() -> dict[str, tuple[int, ...]]:
    """The state_dict of `network.WaypointNet`: two buffers, the encoder's convolutions and linear
    layer (every other module is a ReLU), the head's linear layers."""
    shapes: dict[str, tuple[int, ...]] = {"image_hw": (2,), "scales": (2,)}
    for i, (a, b, k) in enumerate(CONVS):
        shapes[f"encoder.{2 * i}.weight"] = (b, a, k, k)
        shapes[f"encoder.{2 * i}.bias"] = (b,)
    linear = 2 * len(CONVS) + 2  # after the pooling and the flattening
    shapes[f"encoder.{linear}.weight"] = (FEATURES, CONVS[-1][1] * 16)
    shapes[f"encoder.{linear}.bias"] = (FEATURES,)
    for i, (a, b) in enumerate(zip(HEAD, HEAD[1:])):
        shapes[f"head.{2 * i}.weight"] = (b, a)
        shapes[f"head.{2 * i}.bias"] = (b,)
    return shapes
