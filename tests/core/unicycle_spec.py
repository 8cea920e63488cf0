"""The small unicycle spec that the engine and store tests solve (17 x 13 x 12 states, brt)."""


def unicycle_spec(batch_size: int, sensor: str = "") -> str:
    """The spec's text; `sensor` is a `sensor:` line (with its newline) or nothing for the state sensor."""
    return f"""\
visreach: 1
name: unicycle
system:
  states:
    x: {{range: [-2, 2], points: 17}}
    y: {{range: [-2, 2], points: 13}}
    th: {{range: [-3.14159265, 3.14159265], points: 12, periodic: true}}
  controls: {{w: {{}}}}
  parameters: {{v: 1.0}}
  dynamics:
    x: v * cos(th)
    y: v * sin(th)
    th: w
{sensor}policy: {{type: state-feedback, config: {{law: {{w: "-0.5 * x"}}}}}}
failure: x**2 + y**2 >= 1.8**2
analysis: {{type: brt, horizon: 1.0, batch_size: {batch_size}}}
"""
