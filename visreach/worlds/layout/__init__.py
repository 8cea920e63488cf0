"""Floor layouts: one YAML file -> the 3-D boxes a renderer draws and the 2-D obstacle footprints.

The same `Layout` feeds the SAPIEN scene (`parts`: boxes with materials) and the obstacle set
(`footprints`: oriented rectangles on the floor), so the obstacle set is what the camera sees.

World frame: x east, y north, z up, metres; yaw in degrees in the file, counter-clockwise from +x.

File format (version 1; see docs/indoor-navigation.md for a full example)::

    layout: 1
    name: office
    bounds: [0, 0, 16, 14]          # xmin ymin xmax ymax; everything outside counts as occupied
    wall_height: 2.6                # default height of walls (m)
    robot_height: 1.0               # parts whose bottom is lower than this are obstacles
    materials:                      # linear RGB albedo in [0, 1]
      paint: {color: [0.8, 0.78, 0.72], roughness: 0.9}
      carpet: {color: [0.25, 0.27, 0.3], pattern: carpet}     # pattern: plain|carpet|wood|tiles
    floors:  [{rect: [0, 0, 16, 14], material: carpet}]       # drawn in order, later ones on top
    rooms:   [{name: open-office, rect: [0, 0, 8, 5], split: train}]   # for train/test splits
    walls:                          # straight wall segments; openings are doorways (gaps)
      - {from: [0, 0], to: [16, 0], thickness: 0.15, material: paint,
         openings: [{at: 3.0, width: 0.9, height: 2.1}]}      # at = centre, metres from `from`
    glass:                          # glass partitions: wooden sill, posts, rails, a pane
      - {from: [0, 7], to: [6, 7], sill: 0.25, doors: [{at: 4.0, width: 0.9}], openings: [],
         pane: clear}               # clear: not drawn; frosted: drawn in pane_material
    recesses:                       # walls on three sides of rect, open on the fourth (an alcove)
      - {rect: [0.1, 2, 0.9, 3.2], open: east}
    furniture:                      # table desk chair shelf cabinet sofa column box high_table coat_stand pole
      - {type: table, center: [2, 2], size: [1.6, 0.8, 0.75], yaw: 0, material: wood}
      - {type: high_table, center: [5, 2], leg: 0.05}      # top above the robot: only its legs are obstacles
      - {type: chair, center: [2, 1.2], yaw: 90, obstacle: parts}   # seat, back and legs, each its own size
    lights: [{position: [4, 2.5, 2.5], color: [1.0, 0.95, 0.85]}]     # ceiling point lights

Obstacles: every wall piece, recess wall, glass pane, sill, post and door whose bottom is below
`robot_height`; of each piece of furniture, with `obstacle: footprint` (the default but for high_table,
coat_stand and pole) its whole bounding rectangle, with `obstacle: parts` each drawn part whose bottom
is below `robot_height`, at its own size and named by it ("table leg at (2.1, 3.4)"), so the floor
between a bar table's legs is free. Lintels above doorways are drawn but are no obstacle.
"""

from .format import LAYOUT_VERSION, LayoutSpec, MaterialSpec, RoomSpec
from .parts import Box, Rect, part_label, rect_signed_distance
from .plan import Layout, load_layout, parse_layout

__all__ = ["LAYOUT_VERSION", "Box", "Layout", "LayoutSpec", "MaterialSpec", "Rect", "RoomSpec", "load_layout",
           "parse_layout", "part_label", "rect_signed_distance"]
