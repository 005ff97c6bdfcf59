# A three-row shelf (nine slots, shorter books) for the tests that rows are real everywhere: the sim
# builds it, perception reads it, motion derives a view pose per row and reaches every slot, and a sort
# sorts it. No poses.views: motion derives them.
shelf:
  front_x: 0.6
  center_y: 0.0
  slot_pitch: 0.15
  rows: 3
  slots_per_row: 3
  row_board_z: [0.86, 0.68, 0.5]
  inner_depth: 0.18
  inner_height: 0.16
  board_thickness: 0.02
  wall_thickness: 0.02
  slot_depth: 0.07
  wall_clearance: 0.04
classes:
  R:
    rgba: [0.85, 0.1, 0.1, 1.0]
  G:
    rgba: [0.1, 0.7, 0.15, 1.0]
  B:
    rgba: [0.1, 0.2, 0.85, 1.0]
books:
- id: book_r
  cls: R
  size: [0.035, 0.12, 0.12]
- id: book_g
  cls: G
  size: [0.035, 0.12, 0.12]
- id: book_b
  cls: B
  size: [0.035, 0.12, 0.12]
camera:
  width: 640
  height: 480
  fx: 605.0
  fy: 605.0
  cx: 320.0
  cy: 240.0
  mount_frame: panda_hand
  mount: # the optical frame in mount_frame: center [m], roll-pitch-yaw [rad]
    xyz: [0.05, 0.0, 0.04]
    rpy: [0.0, 0.0, 1.5707963267948966]
  depth_min: 0.1
  depth_max: 3.0
poses:
  home: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
calibration_board:
  dictionary: DICT_5X5_100
  squares: [7, 5]
  square_length: 0.035
  marker_length: 0.026
  margin: 0.01
  thickness: 0.003
  xyz: [0.35, 0.4, 0.003]
  rpy: [3.141592653589793, 0.0, 0.0]
default_target: [R, G, B, null, null, null, null, null, null]
