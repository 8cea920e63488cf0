# yaml-language-server: $schema=../docs/visreach.schema.json
visreach: 1
name: taxinet-monitored
description: >
  TaxiNet with a runtime failure monitor (docs/mitigation.md). The same runway, camera and network as
  specs/taxinet.yaml, but the speed v is a control instead of a parameter, so that a fallback can slow
  the aircraft: TinyTaxiNet steers at 5 m/s, and where the monitor's classifier says the image comes
  from a failing state, the fallback steers the same way at 1 m/s. Variant unmonitored is the network
  alone (the same closed loop as taxinet.yaml's morning system); retrained is the network fine-tuned
  on a run's failures (`visreach retrain`); ideal knows the true state.

system:
  states:
    px:    {range: [-11, 11],  points: 101, unit: m,   label: cross-track error}
    py:    {range: [100, 250], points: 101, unit: m,   label: downtrack position}
    theta: {range: [-30, 30],  points: 101, unit: deg, label: heading error}
  controls:
    phi:   {unit: deg, label: steering angle}
    v:     {unit: m/s, label: speed}
  parameters: {L: 5.0}
  dynamics:
    px:    v * sin(radians(theta))
    py:    v * cos(radians(theta))
    theta: degrees(v / L * tan(radians(phi)))

sensor:
  type: sapien-runway
  depends_on: [px, py, theta]
  config: {time_of_day: 9.0}

policy:
  type: monitored
  config:
    inner:
      type: tiny-taxinet
      config: {weights: models/tiny_taxinet.pt, law: {phi: "-0.74 * cte - 0.44 * he", v: 5.0}}
    classifier: models/taxinet_monitor.pt
    threshold: 0.5
    fallback: {law: {phi: "-0.74 * cte - 0.44 * he", v: 1.0}}

failure: abs(px) >= 10

analysis:
  type: brt
  horizon: 8.0
  sample_points: {px: 41, py: 101, theta: 41}
  solver: {type: levelset, config: {accuracy: low}}

report:
  slices:
    - {axes: [px, theta], at: {py: 110}}
    - {axes: [px, theta], at: {py: 160}}
    - {axes: [px, theta], at: {py: 210}}

variants:
  unmonitored:
    policy:
      type: tiny-taxinet
      config: {weights: models/tiny_taxinet.pt, law: {phi: "-0.74 * cte - 0.44 * he", v: 5.0}}
  retrained:
    policy:
      type: tiny-taxinet
      config: {weights: models/tiny_taxinet_retrained.pt, law: {phi: "-0.74 * cte - 0.44 * he", v: 5.0}}
  ideal:
    sensor: {type: state}
    policy: {type: state-feedback, config: {law: {phi: "-0.74 * px - 0.44 * theta", v: 5.0}}}
