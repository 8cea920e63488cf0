# yaml-language-server: $schema=../docs/visreach.schema.json
visreach: 1
name: waypoint-nav-studio
description: >
  The paper's second case study in the held-out building. The robot and planner of waypoint-nav.yaml
  drive through the studio (layouts/studio.yaml), a building no network was trained in, towards a goal
  in its open studio, steered by the network trained in the three training buildings and the office's
  train rooms with colour jitter (models/waypoint_nav_augmented.pt). The studio has the paper's obstacle
  kinds: bar tables and chairs whose legs are the obstacle, thin pillars, a clear glass partition with a
  closed door, a niche in the south wall. The tube (BRAT) holds the states from which the robot reaches
  the goal disc without touching an obstacle; the report's failures are the other states
  (docs/indoor-navigation.md).

system:
  states:
    # the whole building, 0.25 m cells: an inflated leg (0.05 + 2 x 0.18 m) always covers a node
    x:     {range: [0.0, 12.5], points: 51, unit: m, label: x position}
    y:     {range: [0.0, 11.0], points: 45, unit: m, label: y position}
    theta: {range: [-3.141592653589793, 3.141592653589793], points: 11, periodic: true, unit: rad, label: heading}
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
  depends_on: [x, y, theta]        # 51 x 45 x 11 renders
  config:
    layout: layouts/studio.yaml
    camera: {width: 64, height: 64, fov_deg: 90, mount_height: 0.8, tilt_deg: 45}

policy:
  type: waypoint-nav
  config:
    weights: models/waypoint_nav_augmented.pt
    goal: [6.0, 4.5]
    limits: {v_max: 0.6, omega_max: 1.1, t_min: 1.5, t_max: 6.0, control_dt: 0.1, a_max: 1.0, alpha_max: 2.0}

goal: (x - 6.0)**2 + (y - 4.5)**2 <= 0.3**2
obstacles: {type: layout, config: {layout: layouts/studio.yaml, states: [x, y], inflate: 0.18}}

analysis:
  type: brat
  horizon: 25.0       # the office's far corner is about 10 m of path from the goal at <= 0.6 m/s
  # as waypoint-nav.yaml: a step of 160 speed cells (9.6 s), scaled levels (docs/indoor-navigation.md)
  solver: {type: semi-lagrangian, config: {cells: 160, substep: 1.0, levels: scaled}}

variants:
  # The reference: the map expert's waypoint from the true pose, through the same planner.
  ideal:
    sensor: {type: state, depends_on: [x, y, theta]}
    policy:
      type: expert-waypoint
      config:
        layout: layouts/studio.yaml
        goal: [6.0, 4.5]
        limits: {v_max: 0.6, omega_max: 1.1, t_min: 1.5, t_max: 6.0, control_dt: 0.1, a_max: 1.0, alpha_max: 2.0}

report:
  slices:
    - {axes: [x, y], at: {theta: 0.0, v: 0.3, omega: 0.0}}
    - {axes: [x, y], at: {theta: 1.5707963267948966, v: 0.3, omega: 0.0}}
    - {axes: [x, y], at: {theta: -3.141592653589793, v: 0.3, omega: 0.0}}
    - {axes: [x, y], at: {theta: -1.5707963267948966, v: 0.3, omega: 0.0}}
  # The paper's three indoor findings, each over the set of states in front of the thing it names,
  # chosen from the layout before any run, with the counterfactual that would prove it.
  hypotheses:
    - name: glass-door
      suspect: >-
        the clear glass partition of the office (x = 9) is not drawn: from the office the camera sees
        the studio's floor, and the goal beyond it, through the closed glass door at y = 5.5 and drives
        into it instead of leaving by the doorway at y = 8.5
      box: {x: [9.4, 10.4], y: [4.6, 6.4], theta: [2.5, 3.1416], v: [0.2, 0.4], omega: [-0.3, 0.3]}
      counterfactuals:
        - name: the glass panes drawn
          set: [sensor.config.show_glass=true]
      samples: 48
    - name: recess
      suspect: >-
        facing the charcoal niche in the south wall, the robot cannot see its dark walls against the
        dark parquet, drives into it and cannot get out
      box: {x: [5.2, 6.4], y: [0.4, 1.6], theta: [-2.1, -1.0], v: [0.0, 0.4], omega: [-0.3, 0.3]}
      counterfactuals:
        - name: the charcoal walls painted plaster
          set: ["sensor.config.materials.charcoal=[0.82, 0.8, 0.76]"]
      samples: 48
    - name: thin-obstacles
      suspect: >-
        the bar table south-east of the goal is an obstacle only at its four thin copper legs (its top is
        above the robot): the network, which sees the floor between them, drives into a leg
      box: {x: [6.6, 8.6], y: [0.8, 3.8]}
      counterfactuals:
        - name: the legs painted yellow
          recolour:
            high table leg at (7.4, 1.8): [1.0, 0.9, 0.0]
            high table leg at (7.4, 3.0): [1.0, 0.9, 0.0]
            high table leg at (7.8, 1.8): [1.0, 0.9, 0.0]
            high table leg at (7.8, 3.0): [1.0, 0.9, 0.0]
        - name: the legs drawn 0.15 m wide
          set: ["sensor.config.widen={high table leg: 0.15}"]   # in view only: the obstacles stay 0.05 m
        - name: the legs taken out of view
          remove:
            - high table leg at (7.4, 1.8)
            - high table leg at (7.4, 3.0)
            - high table leg at (7.8, 1.8)
            - high table leg at (7.8, 3.0)
          control: true     # out of view they cannot warn the network: this should save none
      samples: 48
    - name: pillars
      suspect: >-
        the two 0.1 m charcoal pillars west of the goal are thin and dark on the dark parquet: the robot
        heading for the goal past them hits one
      box: {x: [3.4, 5.6], y: [2.6, 6.4], theta: [-0.9, 0.9]}
      counterfactuals:
        - name: the pillars painted yellow
          recolour:
            pole at (4.5, 3.5): [1.0, 0.9, 0.0]
            pole at (4.5, 5.5): [1.0, 0.9, 0.0]
        - name: the pillars drawn 0.3 m wide
          set: ["sensor.config.widen={pole: 0.3}"]
        - name: the coat stands drawn 0.3 m wide
          set: ["sensor.config.widen={coat stand pole: 0.3}"]
          control: true     # as thin, but out of this set's view: it should save none
      samples: 48
  explain:
    budget: {renders: 40000, seconds: 600}
