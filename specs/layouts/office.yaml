# An office floor, 16 m x 14 m: open-plan office (south-west), kitchen (south-east), a corridor,
# a meeting room (north-west) and an office behind a glass partition (north-east).
# Format: see visreach/worlds/layout/ and docs/indoor-navigation.md. Units m, yaw in degrees.
# The rooms' `split` says which rooms the waypoint network is trained on (train) and which one is
# held out for its test error (test); the verification spec specs/waypoint-nav.yaml looks at the
# held-out office.
layout: 1
name: office
bounds: [0, 0, 16, 14]
wall_height: 2.6
robot_height: 1.0
ambient: [0.3, 0.3, 0.32]
sun: [0.55, 0.54, 0.5]
background: [0.93, 0.93, 0.95]

materials:
  paint:        {color: [0.80, 0.78, 0.72], roughness: 0.9}
  paint_green:  {color: [0.42, 0.55, 0.45], roughness: 0.9}
  accent:       {color: [0.30, 0.31, 0.34], roughness: 0.95}   # close to the office carpet
  carpet_blue:  {color: [0.26, 0.29, 0.36], pattern: carpet, scale: 1.0, seed: 1}
  carpet_grey:  {color: [0.32, 0.32, 0.33], pattern: carpet, scale: 1.0, seed: 2}
  carpet_red:   {color: [0.40, 0.20, 0.18], pattern: carpet, scale: 1.0, seed: 3}
  tiles:        {color: [0.72, 0.72, 0.70], pattern: tiles, scale: 0.6}
  parquet:      {color: [0.55, 0.38, 0.22], pattern: wood, scale: 1.2}
  oak:          {color: [0.58, 0.42, 0.25], roughness: 0.6, pattern: wood, scale: 0.8}
  white_top:    {color: [0.85, 0.85, 0.83], roughness: 0.5}
  black:        {color: [0.05, 0.05, 0.06], roughness: 0.5}
  chair_red:    {color: [0.55, 0.08, 0.07], roughness: 1.0}
  chair_black:  {color: [0.07, 0.07, 0.08], roughness: 1.0}
  sofa_orange:  {color: [0.70, 0.35, 0.10], roughness: 1.0}
  steel:        {color: [0.55, 0.56, 0.58], roughness: 0.35, metallic: 0.7}

floors:
  - {rect: [0, 0, 16, 14], material: carpet_grey}
  - {rect: [0, 0, 9, 6], material: carpet_blue}          # open office
  - {rect: [9, 0, 16, 6], material: tiles}               # kitchen
  - {rect: [0, 6, 16, 7.6], material: parquet}           # corridor
  - {rect: [0, 7.6, 6, 14], material: carpet_red}        # meeting room
  - {rect: [6, 7.6, 16, 14], material: carpet_grey}      # office

rooms:
  - {name: open-office, rect: [0, 0, 9, 6], split: train}
  - {name: kitchen, rect: [9, 0, 16, 6], split: train}
  - {name: corridor, rect: [0, 6, 16, 7.6], split: train}
  - {name: meeting-room, rect: [0, 7.6, 6, 14], split: train}
  - {name: office, rect: [6, 7.6, 16, 14], split: test}

walls:
  # outer walls
  - {from: [0, 0], to: [16, 0], thickness: 0.2, material: paint}
  - {from: [16, 0], to: [16, 7.6], thickness: 0.2, material: paint}
  - {from: [16, 7.6], to: [16, 14], thickness: 0.2, material: accent}      # the office's dark wall
  - {from: [16, 14], to: [0, 14], thickness: 0.2, material: paint}
  - {from: [0, 14], to: [0, 0], thickness: 0.2, material: paint}
  # corridor, south side: doors into the open office (x = 3, 7) and the kitchen (x = 12.5)
  - {from: [0, 6], to: [16, 6], material: paint,
     openings: [{at: 3.0, width: 1.0}, {at: 7.0, width: 0.9}, {at: 12.5, width: 1.0}]}
  # corridor, north-west side: the meeting room's door at x = 3
  - {from: [0, 7.6], to: [6, 7.6], material: paint_green, openings: [{at: 3.0, width: 0.9}]}
  # open office | kitchen, doorway at y = 3
  - {from: [9, 0], to: [9, 6], material: paint, openings: [{at: 3.0, width: 0.9}]}
  # meeting room | office, door at y = 11
  - {from: [6, 7.6], to: [6, 14], material: paint_green, openings: [{at: 3.4, width: 0.9}]}

glass:
  # the office's glass partition to the corridor: a closed glass door at x = 9 and an open
  # doorway at x = 13; the wooden sill is only 0.25 m high
  - {from: [6, 7.6], to: [16, 7.6], sill: 0.25, height: 2.1, frame: 0.05,
     doors: [{at: 3.0, width: 0.9}], openings: [{at: 7.0, width: 1.0}]}

furniture:
  # --- open office (train)
  - {type: desk, center: [2.2, 1.6], yaw: 0, material: white_top}
  - {type: desk, center: [2.2, 2.9], yaw: 180, material: white_top}
  - {type: desk, center: [4.2, 1.6], yaw: 0, material: white_top}
  - {type: desk, center: [4.2, 2.9], yaw: 180, material: white_top}
  - {type: chair, center: [2.2, 0.95], yaw: 90, material: chair_black}
  - {type: chair, center: [4.2, 0.95], yaw: 90, material: chair_black}
  - {type: chair, center: [2.2, 3.55], yaw: -90, material: chair_black}
  - {type: chair, center: [4.2, 3.55], yaw: -90, material: chair_black}
  - {type: desk, center: [7.3, 1.2], yaw: 0, size: [1.6, 0.8, 0.75], material: oak}
  - {type: chair, center: [7.3, 1.95], yaw: -90, material: chair_red}
  - {type: shelf, center: [8.72, 4.6], yaw: 90, size: [1.4, 0.4, 1.8]}
  - {type: column, center: [5.6, 4.6]}
  - {type: cabinet, center: [0.45, 5.2], yaw: -90, size: [0.9, 0.5, 1.1], material: steel}
  - {type: sofa, center: [2.6, 5.45], yaw: 180, size: [1.8, 0.8, 0.8], material: sofa_orange}
  # --- kitchen (train)
  - {type: cabinet, center: [12.5, 0.4], yaw: 0, size: [4.0, 0.6, 0.9], material: white_top}
  - {type: table, center: [12.3, 3.0], size: [1.4, 0.9, 0.75], material: oak}
  - {type: chair, center: [11.3, 3.0], yaw: 0, material: chair_red}
  - {type: chair, center: [13.3, 3.0], yaw: 180, material: chair_red}
  - {type: chair, center: [12.0, 2.25], yaw: 90, material: chair_red}
  - {type: chair, center: [12.6, 3.75], yaw: -90, material: chair_red}
  - {type: sofa, center: [15.5, 3.6], yaw: 90, size: [1.8, 0.8, 0.8], material: sofa_orange}
  - {type: box, center: [9.6, 5.5], size: [0.5, 0.5, 0.6], material: paint_green}     # a bin
  # --- corridor (train): a pillar leaves 0.6 m on each side
  - {type: column, center: [11.0, 6.8], size: [0.4, 0.4, null]}
  - {type: cabinet, center: [1.2, 7.35], yaw: 180, size: [1.2, 0.4, 1.0], material: steel}
  # --- meeting room (train)
  - {type: table, center: [3.0, 11.0], size: [2.6, 1.2, 0.75], material: oak}
  - {type: chair, center: [2.2, 10.1], yaw: 90, material: chair_black}
  - {type: chair, center: [3.8, 10.1], yaw: 90, material: chair_black}
  - {type: chair, center: [2.2, 11.9], yaw: -90, material: chair_black}
  - {type: chair, center: [3.8, 11.9], yaw: -90, material: chair_black}
  - {type: chair, center: [1.3, 11.0], yaw: 0, material: chair_black}
  - {type: shelf, center: [0.3, 9.2], yaw: -90, size: [1.6, 0.4, 1.8]}
  - {type: cabinet, center: [5.0, 13.6], yaw: 0, size: [1.2, 0.5, 0.9], material: white_top}
  # --- office (test)
  - {type: desk, center: [8.8, 10.2], yaw: 0, material: white_top}
  - {type: desk, center: [8.8, 11.5], yaw: 180, material: white_top}
  - {type: chair, center: [8.8, 9.55], yaw: 90, material: chair_black}
  - {type: chair, center: [8.8, 12.15], yaw: -90, material: chair_black}
  - {type: table, center: [12.6, 11.0], size: [1.2, 1.2, 0.74], material: oak}
  - {type: chair, center: [12.6, 10.15], yaw: 90, material: chair_red}
  - {type: chair, center: [11.75, 11.0], yaw: 0, material: chair_red}
  - {type: cabinet, center: [12.6, 9.15], yaw: 0, size: [1.0, 0.45, 1.0], material: steel}   # chair-cabinet gap looks passable
  - {type: shelf, center: [15.7, 10.2], yaw: 90, size: [1.4, 0.4, 1.8]}
  - {type: cabinet, center: [15.62, 8.7], yaw: 90, size: [0.8, 0.55, 1.0], material: white_top}
  - {type: desk, center: [14.3, 13.45], yaw: 180, material: oak}
  - {type: chair, center: [14.3, 12.8], yaw: 90, material: chair_black}
  - {type: sofa, center: [7.0, 13.45], yaw: 0, size: [1.8, 0.8, 0.8], material: sofa_orange}

lights:
  - {position: [2.5, 2.5, 2.5]}
  - {position: [6.5, 3.0, 2.5]}
  - {position: [12.5, 3.0, 2.5], color: [1.0, 1.0, 1.0]}
  - {position: [4.0, 6.8, 2.5], color: [0.9, 0.85, 0.7]}
  - {position: [12.0, 6.8, 2.5], color: [0.9, 0.85, 0.7]}
  - {position: [3.0, 11.0, 2.5]}
  - {position: [9.0, 10.8, 2.5], color: [0.95, 0.97, 1.0]}
  - {position: [13.5, 11.5, 2.5], color: [0.95, 0.97, 1.0]}
