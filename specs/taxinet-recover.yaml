# yaml-language-server: $schema=../docs/visreach.schema.json
visreach: 1
name: taxinet-recover
description: >
  TaxiNet with a runtime monitor whose fallback recovers instead of stopping (docs/mitigation.md,
  "A fallback that recovers"). Where the monitor fires, the network's cross-track estimate is not
  trusted: on the vision-induced failures it has the wrong sign two times in three, while its heading
  estimate has the right sign 98.6% of the time. So the fallback steers on the heading estimate alone,
  with twice the gain and the steering held to +-30 deg, straightening the aircraft before it reaches
  the edge, and keeps 5 m/s. The closed loop is a state feedback (the field is sampled state by state),
  so the fallback has no memory of a last trusted estimate. The speed v is a state as in
  specs/taxinet-brake.yaml. Variants: brake (that spec's fallback, brake at 3 m/s^2), slow (down to
  1 m/s, the same steering: only delays failures), unmonitored (the network alone), night and
  night-unmonitored (the same at time_of_day 21, with a night classifier), improved and night-improved
  (the network retrained until no cell newly fails) and ideal. Each classifier is
  trained on records from a grid offset from this spec's, none of them on a pose of its sample grids
  (`dataset --avoid`, `train-monitor --verify`), and armed only while the aircraft moves.

system:
  states:
    px:    {range: [-11, 11],  points: 101, unit: m,   label: cross-track error}
    py:    {range: [100, 250], points: 101, unit: m,   label: downtrack position}
    theta: {range: [-30, 30],  points: 101, unit: deg, label: heading error}
    v:     {range: [0, 5],     points: 6,   unit: m/s, label: speed}
  controls:
    phi:   {unit: deg, label: steering angle}
    a:     {unit: m/s^2, label: acceleration}
  parameters: {L: 5.0}
  dynamics:
    px:    v * sin(radians(theta))
    py:    v * cos(radians(theta))
    theta: degrees(v / L * tan(radians(phi)))
    v:     a * (v > 0)

sensor:
  type: sapien-runway
  depends_on: [px, py, theta]
  config: {time_of_day: 9.0}

policy:
  type: monitored
  config:
    inner:
      type: tiny-taxinet
      config: {weights: models/tiny_taxinet.pt, law: {phi: "-0.74 * cte - 0.44 * he", a: "2 * (5 - v)"}}
    classifier: models/taxinet_monitor_morning.pt
    # from the closed-loop sweep (`visreach sweep-monitor`, coarse uniform run at 40 s): 1.75% false fires
    # on the safe states at 5 m/s, 99.5% of the vision-induced cells removed; 0.99 fired on 2.2%
    threshold: 0.995
    fallback: {law: {phi: "clip(-2 * he, -30, 30)", a: "2 * (5 - v)"}}
    # A stopped aircraft stays where it is (v' = 0 at v = 0) under any control, so a fire there has
    # nothing to mitigate: the monitor is armed only while moving (the speed is the aircraft's own).
    armed: "v > 0"

failure: abs(px) >= 10

analysis:
  type: brt
  # A fallback that only delays a failure shrinks a short horizon's tube without saving anyone, so the
  # variants are compared at 40 s, where the tubes have stopped growing (each run's horizon check says
  # so). The semi-Lagrangian solver carries the value along the loop's paths; the level-set solver's
  # extrapolated boundary blew up at the heading range's edges under the recovering law's strong turn.
  horizon: 40.0
  sample_points: {px: 41, py: 101, theta: 41}
  sampling: {mode: adaptive, start: {px: 11, py: 26, theta: 11}, band: 0}  # as specs/taxinet.yaml
  solver: {type: semi-lagrangian, config: {cells: 16, substep: 1.0, converge: 0.001}}

report:
  slices:
    - {axes: [px, theta], at: {py: 110, v: 5}}
    - {axes: [px, theta], at: {py: 160, v: 5}}
    - {axes: [px, theta], at: {py: 210, v: 5}}

variants:
  brake:
    policy:
      type: monitored
      config:
        inner:
          type: tiny-taxinet
          config: {weights: models/tiny_taxinet.pt, law: {phi: "-0.74 * cte - 0.44 * he", a: "2 * (5 - v)"}}
        classifier: models/taxinet_monitor_morning.pt
        threshold: 0.995
        fallback: {law: {phi: "-0.74 * cte - 0.44 * he", a: -3.0}}
        armed: "v > 0"
  slow:
    policy:
      type: monitored
      config:
        inner:
          type: tiny-taxinet
          config: {weights: models/tiny_taxinet.pt, law: {phi: "-0.74 * cte - 0.44 * he", a: "2 * (5 - v)"}}
        classifier: models/taxinet_monitor_morning.pt
        threshold: 0.995
        fallback: {law: {phi: "-0.74 * cte - 0.44 * he", a: "2 * (1 - v)"}}
        armed: "v > 0"
  unmonitored:
    policy:
      type: tiny-taxinet
      config: {weights: models/tiny_taxinet.pt, law: {phi: "-0.74 * cte - 0.44 * he", a: "2 * (5 - v)"}}
  # night (time_of_day 21): the morning classifier fires on every night image, so night has its own,
  # trained on night records that share no pose with this spec's sample grids (docs/mitigation.md)
  night:
    sensor: {config: {time_of_day: 21.0}}
    policy:
      type: monitored
      config:
        inner:
          type: tiny-taxinet
          config: {weights: models/tiny_taxinet.pt, law: {phi: "-0.74 * cte - 0.44 * he", a: "2 * (5 - v)"}}
        classifier: models/taxinet_monitor_night.pt
        # from `visreach sweep-monitor` on a coarse uniform night run at 40 s: 1.9% false fires on the
        # safe states at 5 m/s, 95.6% of the vision-induced cells removed (0.998: 2.1%, 96.3%)
        threshold: 0.999
        fallback: {law: {phi: "clip(-2 * he, -30, 30)", a: "2 * (5 - v)"}}
        armed: "v > 0"
  night-unmonitored:
    sensor: {config: {time_of_day: 21.0}}
    policy:
      type: tiny-taxinet
      config: {weights: models/tiny_taxinet.pt, law: {phi: "-0.74 * cte - 0.44 * he", a: "2 * (5 - v)"}}
  # the network retrained by `visreach improve --focus --exclude-band 0 --regressions` from this spec's
  # runs (docs/mitigation.md): the first round with no newly failing cell, morning round 3, night round 2;
  # trained on records that share no pose with this spec's sample grids
  improved:
    policy:
      type: tiny-taxinet
      config: {weights: models/tiny_taxinet_improved.pt, law: {phi: "-0.74 * cte - 0.44 * he", a: "2 * (5 - v)"}}
  night-improved:
    sensor: {config: {time_of_day: 21.0}}
    policy:
      type: tiny-taxinet
      config: {weights: models/tiny_taxinet_improved_night.pt, law: {phi: "-0.74 * cte - 0.44 * he", a: "2 * (5 - v)"}}
  ideal:
    sensor: {type: state, depends_on: [px, py, theta, v]}
    policy: {type: state-feedback, config: {law: {phi: "-0.74 * px - 0.44 * theta", a: "2 * (5 - v)"}}}
