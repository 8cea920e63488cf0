# An inverted pendulum held upright by a controller that reads its angle from a 32x32 camera
# image. Which starting states let it fall past 1 rad within 3 s — with a perfect angle sensor,
# with the camera, and with the camera dazzled by a glare spot?
# Run: VISREACH_PLUGINS=pendulum visreach verify specs/pendulum.yaml   (after pip install -e .)
visreach: 1
name: pendulum
description: >
  Inverted pendulum (g = 9.81, l = 1 m, m = 1 kg) with a torque limit of 6 N m, below m g l, so
  past about 0.66 rad it cannot be held statically. The camera policy estimates the angle from
  image moments; the ideal variant feeds the same PD law the true angle; the glare variant adds a
  bright spot to the picture.

system:
  states:
    theta: {range: [-1.25, 1.25], points: 51, unit: rad, label: angle from upright}
    omega: {range: [-3.0, 3.0], points: 51, unit: rad/s, label: angular rate}
  controls:
    u: {unit: N m, label: pivot torque}
  dynamics:
    type: pendulum
    config: {gravity: 9.81, length: 1.0, mass: 1.0, damping: 0.1}

sensor:
  type: pendulum-camera
  depends_on: [theta]          # one picture per angle, shared by every rate
  config: {size: 32}

policy:
  type: pendulum-moments
  config: {gains: {angle: 20.0, rate: 5.0}, max_torque: 6.0}

failure: abs(theta) >= 1.0

analysis:
  type: brt
  horizon: 3.0
  solver: {type: levelset, config: {accuracy: medium}}

report:
  slices:
    - {axes: [theta, omega]}

variants:
  ideal:
    sensor: {type: state, depends_on: [theta, omega]}   # the law reads the rate too
    policy:
      type: state-feedback
      config: {law: {u: "clip(-(20 * theta + 5 * omega), -6, 6)"}}
  glare:
    sensor: {config: {glare: {x: 0.8, y: 0.15, radius: 2.0, level: 200}}}
