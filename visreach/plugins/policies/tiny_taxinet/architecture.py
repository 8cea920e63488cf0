"""TinyTaxiNet's shape, without torch: the layer widths, the outputs and the state_dict's names and
shapes (what `validate` checks a weights file against)."""

from __future__ import annotations

LAYERS = (128, 16, 8, 8, 2)
OUTPUTS = ("cte", "he")


def state_shapes() -> dict[str, tuple[int, ...]]:
    """The state_dict of `network.TinyTaxiNet`: net.{0,2,4,6}.weight [out, in] and .bias [out]."""
    shapes = {}
    for i, (a, b) in enumerate(zip(LAYERS, LAYERS[1:])):
        shapes[f"net.{2 * i}.weight"] = (b, a)
        shapes[f"net.{2 * i}.bias"] = (b,)
    return shapes
