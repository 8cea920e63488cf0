# yaml-language-server: $schema=../docs/visreach.schema.json
visreach: 1
name: taxinet
description: >
  The paper's first case study. An aircraft taxis down a 20 m wide runway, steered by a
  proportional controller fed TinyTaxiNet's estimates of its cross-track and heading errors, which
  the network reads from a wing camera's image. The tube holds the starting states from which the
  aircraft leaves the runway within 8 s, in the morning (this system), under the ideal controller
  that knows the true state (variant ideal), and at night (variant night).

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

sensor:
  type: sapien-runway
  depends_on: [px, py, theta]
  config: {time_of_day: 9.0}

policy:
  type: tiny-taxinet
  config:
    weights: models/tiny_taxinet.pt
    gains: {cte: -0.74, he: -0.44}

failure: abs(px) >= 10

analysis:
  type: brt
  horizon: 8.0
  # The paper sampled the controller uniformly on 41 x 101 x 41 and solved the tube on 101^3. Here
  # that grid is the finest level of adaptive sampling: all of 11 x 26 x 11 first, then only the
  # poses of the cells the tube's boundary passes through at 21 x 51 x 21 and at 41 x 101 x 41
  # (band 0, docs/spec.md; band 1 adds a cell's margin for about 30% more renders). For the
  # paper's recipe as it was: --set analysis.sampling.mode=uniform
  sample_points: {px: 41, py: 101, theta: 41}
  sampling: {mode: adaptive, start: {px: 11, py: 26, theta: 11}, band: 0}
  solver: {type: levelset, config: {accuracy: low}}

report:
  slices:
    - {axes: [px, theta], at: {py: 110}}
    - {axes: [px, theta], at: {py: 160}}
    - {axes: [px, theta], at: {py: 210}}
  # The studies of docs/taxinet.md, tested by every verify (docs/spec.md#hypotheses): each box is the
  # region the study found, its counterfactuals those it tried by hand (scripts/taxinet_ablation.py).
  hypotheses:
    - name: exit-taxiway
      suspect: >-
        near py 200, on the right half with the nose right, the exit taxiway's pavement and centreline
        look like a runway and the network steers onto them (finding 2's mechanism, another feature)
      box: {px: [1, 7], py: [194, 208], theta: [15, 30]}
      counterfactuals:
        - name: exit taxiway surface removed
          remove: [right exit taxiway pavement over the grass, right exit taxiway centreline]
        - name: image region of the taxiway masked
          mask: ["150,44,256,100:mean"]
        - name: its yellow lead-in lines removed
          remove: [right exit lead-in line]
        - name: left entrance taxiway removed
          remove: [left entrance taxiway pavement over the grass, left entrance taxiway centreline]
          control: true
      samples: 12
    - name: touchdown-bars
      suspect: >-
        near py 110, heading left, the touchdown-zone bars (finding 2's side-strip marking) are taken for
        the centreline
      box: {px: [-8.8, -4.8], py: [100, 121], theta: [-30, -14]}
      counterfactuals:
        - name: touchdown-zone bars removed
          remove: [touchdown-zone bars 150 m past the threshold (left), touchdown-zone bars 150 m past the threshold (right)]
      samples: 12
    - name: night-only-strip
      variant: night
      suspect: >-
        at night, near the left edge at py 160-205 heading left, the centreline is too dark to see
        (finding 3): the states that fail at night and not in the morning
      box: {px: [-10, -8.5], py: [160, 205], theta: [-14, -5]}
      safe_with: [nominal]
      counterfactuals:
        - name: the image blended to the morning
          blend: ["0,0,256,128:nominal:1.0"]
        - name: the lower half (the runway near the wing) blended to the morning
          blend: ["0,64,256,128:nominal:1.0"]
        - name: the centreline painted white
          recolour: {centreline: [0.9, 0.9, 0.88]}
      samples: 12
  # verify splits each confirmed vision-induced mode by mechanism and explains each part (scene parts,
  # visibility, occlusion) within this budget, shared by the modes, then the morning-only and night-only
  # modes with what is left; `visreach explain` goes deeper. The vision-induced modes took 17,476 renders
  # cold, the two difference modes 5,295 more (docs/taxinet.md)
  explain:
    budget: {renders: 32000, seconds: 150}

variants:
  ideal:
    sensor: {type: state}
    policy: {type: state-feedback, config: {law: {phi: "-0.74 * px - 0.44 * theta"}}}
  night:
    sensor: {config: {time_of_day: 21.0}}
