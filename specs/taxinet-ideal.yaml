# yaml-language-server: $schema=../docs/visreach.schema.json
visreach: 1
name: taxinet-ideal
description: >
  TaxiNet aircraft taxiing down a runway under the ideal controller, which is fed the true
  cross-track and heading errors instead of a camera's estimate. Its tube is the reference the
  vision-based runs are compared with.

system:
  states:
    px:    {range: [-11, 11],  points: 101, unit: m,   label: cross-track error}
    py:    {range: [100, 250], points: 101, unit: m,   label: downtrack position}
    theta: {range: [-30, 30],  points: 101, unit: deg, label: heading error}
  controls:
    phi:   {unit: deg, label: steering angle}
  parameters: {v: 5.0, L: 5.0}
  dynamics:
    px:    v * sin(radians(theta))
    py:    v * cos(radians(theta))
    theta: degrees(v / L * tan(radians(phi)))

sensor: {type: state}
policy:
  type: state-feedback
  config:
    law: {phi: "-0.74 * px - 0.44 * theta"}

failure: abs(px) >= 10

analysis:
  type: brt
  horizon: 8.0
  solver: {type: levelset, config: {accuracy: low}}

report:
  slices:
    - {axes: [px, theta], at: {py: 110}}
    - {axes: [px, theta], at: {py: 160}}
    - {axes: [px, theta], at: {py: 210}}
