# yaml-language-server: $schema=../docs/visreach.schema.json
visreach: 1
name: waypoint-nav
description: >
  The paper's second case study. A wheeled robot (5-D unicycle with acceleration inputs) drives
  through an office towards a goal, steered by a CNN that predicts a waypoint from its camera image,
  the goal in its own frame, v and omega, and a third-order spline planner whose first-step
  accelerations are the control. The tube (BRAT) holds the states from which the robot reaches the
  goal disc (0.3 m) without touching an obstacle inflated by its radius (0.18 m); the report's
  failures are the other states. The office is built from layouts/office.yaml, which makes both the
  camera's scene and the obstacle set; the region is the held-out office the network never saw in
  training (see docs/indoor-navigation.md).

system:
  states:
    x:     {range: [6.0, 16.0], points: 51, unit: m, label: x position}
    y:     {range: [4.5, 14.5], points: 51, unit: m, label: y position}
    theta: {range: [-3.141592653589793, 3.141592653589793], points: 11, periodic: true, unit: rad, label: heading}
    # v and omega at the paper's 11 points: at 6 the tubes differ from these on 2.9% (camera) and 5.0%
    # (expert) of the free states at the shared nodes; the cold run takes about 6 minutes on 2 cores
    # (the sensor sees x, y, theta only: 28,611 renders either way; docs/indoor-navigation.md)
    v:     {range: [0.0, 0.6], points: 11, unit: m/s, label: speed}
    omega: {range: [-1.1, 1.1], points: 11, unit: rad/s, label: turn rate}
  controls:
    a:     {unit: m/s^2, label: linear acceleration}
    alpha: {unit: rad/s^2, label: angular acceleration}
  dynamics:
    x:     v * cos(theta)
    y:     v * sin(theta)
    theta: omega
    v:     a
    omega: alpha

sensor:
  type: sapien-indoor
  depends_on: [x, y, theta]        # 51 x 51 x 11 renders, not 1 million
  config:
    layout: layouts/office.yaml
    camera: {width: 64, height: 64, fov_deg: 90, mount_height: 0.8, tilt_deg: 45}

policy:
  type: waypoint-nav
  config:
    weights: models/waypoint_nav.pt
    goal: [11.0, 9.5]
    limits: {v_max: 0.6, omega_max: 1.1, t_min: 1.5, t_max: 6.0, control_dt: 0.1, a_max: 1.0, alpha_max: 2.0}

goal: (x - 11.0)**2 + (y - 9.5)**2 <= 0.3**2
obstacles: {type: layout, config: {layout: layouts/office.yaml, states: [x, y], inflate: 0.18}}

analysis:
  type: brat
  horizon: 25.0       # the farthest corners are about 12 m of path from the goal at <= 0.6 m/s
  # semi-lagrangian, not levelset: the closed loop jumps (a heading that clears a door frame beside one
  # that hits it), and a finite-difference scheme smears the value across such jumps at every CFL step,
  # a fraction of a cell each, so the reach-avoid set erodes over the 25 s horizon: with levelset
  # (medium, scaled levels) the expert's tube held 48% of the free floor and agreed with 66% of 200
  # seeded rollouts. This solver traces each node's characteristic once for a step of 160 cells (9.6 s
  # here: the speed axis's cells are 0.06 m/s) and interpolates the value three times in all; at 80
  # cells, six times, the expert's tube agreed with 93.0% of 200 seeded rollouts, at 160 with 99.0%
  # (docs/indoor-navigation.md).
  # levels: scaled: the goal's level function ((x-11)^2 + (y-9.5)^2 - 0.09: -0.09 inside, up to 50 at
  # the far corners) and the obstacles' each divided by its depth and clipped to [-1, 1], so that the
  # value's jumps are of the same size on both sides (docs/solver.md).
  solver: {type: semi-lagrangian, config: {cells: 160, substep: 1.0, levels: scaled}}

variants:
  # The reference: the map expert's waypoint from the true pose, through the same planner. What
  # fails with the camera but not here is what vision costs.
  ideal:
    sensor: {type: state, depends_on: [x, y, theta]}
    policy:
      type: expert-waypoint
      config:
        layout: layouts/office.yaml
        goal: [11.0, 9.5]
        limits: {v_max: 0.6, omega_max: 1.1, t_min: 1.5, t_max: 6.0, control_dt: 0.1, a_max: 1.0, alpha_max: 2.0}

report:
  slices:
    - {axes: [x, y], at: {theta: 0.0, v: 0.3, omega: 0.0}}
    - {axes: [x, y], at: {theta: 1.5707963267948966, v: 0.3, omega: 0.0}}
    - {axes: [x, y], at: {theta: -3.141592653589793, v: 0.3, omega: 0.0}}
    - {axes: [x, y], at: {theta: -1.5707963267948966, v: 0.3, omega: 0.0}}
  # The paper's three indoor findings as tests that every verify runs (docs/spec.md#hypotheses), each
  # over a box around the start scripts/indoor_check.py tried by hand, with its counterfactual.
  hypotheses:
    - name: glass-door
      suspect: >-
        the closed glass door at x = 9 in the partition y = 7.6 is not drawn (clear glass): the camera
        sees the floor through it and drives into it
      box: {x: [8.7, 9.3], y: [6.4, 7.1], theta: [1.2, 2.0], v: [0.2, 0.4], omega: [-0.3, 0.3]}
      counterfactuals:
        - name: the glass pane drawn
          set: [sensor.config.show_glass=true]
      samples: 12
    - name: recess
      suspect: >-
        facing the recess by the shelf and cabinet against the dark east wall, the robot cannot see the
        wall (close to the carpet's colour) and drives into the recess
      box: {x: [14.2, 15.0], y: [8.9, 9.7], theta: [-0.6, 0.6], v: [0.2, 0.4], omega: [-0.3, 0.3]}
      counterfactuals:
        - name: the dark wall recoloured light
          set: ["sensor.config.materials.accent=[0.80, 0.78, 0.72]"]
      samples: 12
    - name: thin-obstacles
      suspect: >-
        the paper's thin obstacles (chair legs) cannot be tested in this layout: its chairs are solid
        boxes with no legs. This entry tests the nearest question, past the chair by the square table:
        does the chair's look (dark red, near the carpet) make the robot hit it
      box: {x: [11.0, 11.6], y: [12.0, 12.6], theta: [-2.0, -1.2], v: [0.2, 0.4], omega: [-0.3, 0.3]}
      counterfactuals:
        - name: the chairs painted yellow
          set: ["sensor.config.materials.chair_red=[0.9, 0.9, 0.1]"]
      samples: 12
  # verify explains each confirmed vision-induced mode within this budget (a rollout here is 250 frames)
  explain:
    budget: {renders: 40000, seconds: 600}
