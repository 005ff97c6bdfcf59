# The cell: one config shared by sim_arm, motion, perception and the sorter.
# Robot base frame: x forward (towards the shelf), y left, z up; meters and radians.
robot: panda   # panda or fr3: the joint limits motions are planned to (both share the kinematics)
drivers:       # what `sonrt up` starts for the arm and the camera: sim_arm (both, simulated) or the hardware drivers
  arm: sim_arm     # or franka (robot: fr3)
  camera: sim_arm  # or realsense
shelf:
  front_x: 0.60
  center_y: 0.0
  slot_pitch: 0.15
  rows: 2
  slots_per_row: 3
  row_board_z: [0.80, 0.50]   # top row, bottom row: high enough for a level grasp (joint 6 limit)
  inner_depth: 0.18
  inner_height: 0.28
  board_thickness: 0.02
  wall_thickness: 0.02
  slot_depth: 0.07    # a standing book's spine is 1 cm behind the front face
  wall_clearance: 0.04   # the hand is 20 cm wide: at an outer slot it stays 1.5 cm clear of the wall
classes:
  R: {rgba: [0.85, 0.10, 0.10, 1.0]}
  G: {rgba: [0.10, 0.70, 0.15, 1.0]}
  B: {rgba: [0.10, 0.20, 0.85, 1.0]}
books:
  - {id: book_r, cls: R, size: [0.035, 0.12, 0.20]}
  - {id: book_g, cls: G, size: [0.035, 0.12, 0.20]}
  - {id: book_b, cls: B, size: [0.035, 0.12, 0.20]}
camera:   # RealSense D415-like color stream at 640x480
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
  views:   # one per row, top first (without them motion derives them from the shelf)
    - [0.0, -1.189, 0.0, -1.826, 0.0, 2.033, 0.785]   # camera 0.55 m from the top row, 10 deg down
    - [0.0, -1.096, 0.0, -1.852, 0.0, 1.716, 0.785]   # camera 0.55 m from the bottom row, 35 deg down
calibration_board:   # ChArUco, lying face up on the table left of the shelf, clear of every pick and place
  dictionary: DICT_5X5_100
  squares: [7, 5]
  square_length: 0.035
  marker_length: 0.026
  margin: 0.01
  thickness: 0.003
  xyz: [0.35, 0.40, 0.003]            # the face's center: where views aim (the estimate does not use it)
  rpy: [3.141592653589793, 0.0, 0.0]  # board x along base x, board z (into the board) down
default_target: [R, G, B, null, null, null]
