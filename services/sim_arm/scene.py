"""The MuJoCo world of the cell, built with MjSpec: the Panda from its URDF, the shelf, the books, the wrist camera.

Everything geometric comes from the cell config, so the simulator, the planner and perception agree on
where a slot is. Names of the elements the simulator drives are the constants below.
"""

from __future__ import annotations

import mujoco
import numpy as np

from schemas.config import BookConfig, CalibrationBoardConfig, CellConfig
from sonrt import charuco
from sonrt.robot_model import ARM_JOINTS, FINGER_JOINTS, GRIPPER_MAX_FORCE, ROBOT_LIMITS, panda_mjspec
from sonrt.transforms import rpy_matrix

# Arm position servos (measured to track well, see stack-facts): stiffness per joint, damping a tenth.
ARM_KP = (4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0)
ARM_KV_RATIO = 0.1
ARM_FORCE_LIMIT = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
ARM_ARMATURE = 0.1
# The hand: one position servo on a tendon that averages both fingers (so its length is half the width).
GRIPPER_KP = 1000.0
GRIPPER_KV = 50.0
# The servo target may go below "closed" so that a grasp can press with its full force on a thin object.
GRIPPER_CTRL_MIN = -0.15
GRIPPER_HALF_STROKE = 0.04
PAD_FRICTION = 1.5

FLOOR = "floor"
SHELF_BODY = "shelf"
CALIBRATION_BOARD = "calibration_board"
CAMERA = "wrist_camera"
TCP_SITE = "tcp"
GRIPPER_ACTUATOR = "gripper"
FINGER_TENDON = "finger_width"
PADS = ("left_pad", "right_pad")
LIGHTS = ("key_light", "fill_light")

# Contact classes: the robot touches the world but not itself (the URDF's meshes overlap at the joints),
# the world touches everything.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 1, 2
WORLD_CONTYPE, WORLD_CONAFFINITY = 2, 3

LINK_RGBA = (0.92, 0.92, 0.94, 1.0)
HAND_RGBA = (0.25, 0.25, 0.28, 1.0)
SHELF_RGBA = (0.72, 0.55, 0.36, 1.0)
FLOOR_RGBA = (0.45, 0.47, 0.50, 1.0)


def arm_actuator(joint: str) -> str:
    return f"servo_{joint}"


def book_body(book_id: str) -> str:
    return f"book_{book_id}"


def matrix_quat(rotation: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=float).reshape(9))
    return quat


# MuJoCo cameras look along -z with y up; an optical frame looks along +z with y down.
OPTICAL_TO_MUJOCO_CAMERA = np.diag([1.0, -1.0, -1.0])


def camera_quat(optical_rotation: np.ndarray) -> np.ndarray:
    """Orientation of a MuJoCo camera whose optical frame has `optical_rotation` in its parent."""
    return matrix_quat(optical_rotation @ OPTICAL_TO_MUJOCO_CAMERA)


def build_scene(cell: CellConfig, timestep: float = 0.002) -> mujoco.MjSpec:
    spec = panda_mjspec()
    spec.modelname = "sonrt_cell"
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0  # stiff friction: a held book must not creep out of the pads
    spec.option.noslip_iterations = 3
    # Bodies at rest sleep (MuJoCo's islands): a shelf of standing books costs no contacts until the hand,
    # a person or a fault wakes them; the actuated arm stays awake.
    spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    spec.visual.global_.offwidth = max(cell.camera.width, 640)
    spec.visual.global_.offheight = max(cell.camera.height, 480)
    spec.visual.map.znear = 0.01  # of the model extent: keeps near-field depth precise
    # The URDF's visual meshes were dropped when it was parsed; left on, the flag would also drop
    # every material and texture at compile time (the calibration board's print among them).
    spec.compiler.discardvisual = False
    _configure_robot(spec, cell)
    _add_world(spec)
    _add_shelf(spec, cell)
    if cell.calibration_board is not None:
        _add_calibration_board(spec, cell.calibration_board)
    for book, rgba in world_books(cell):
        _add_book(spec, book, rgba)
    return spec


STRANGER_SIZE = (0.035, 0.12, 0.20)
UNKNOWN_COLOR_CLASS = "grey"  # no hue: nothing in an HSV color dictionary matches it
UNKNOWN_COLOR_RGBA = (0.55, 0.55, 0.55, 1.0)


def world_books(cell: CellConfig) -> list[tuple[BookConfig, tuple[float, float, float, float]]]:
    """Every book in the simulated world with its color: the cell's own, and two it does not own that a
    person may bring to the shelf (sim only): one more of the cell's first class, and one of a color no
    class has."""
    own = [(book, cell.classes[book.cls].rgba) for book in cell.books]
    first = next(iter(cell.classes))
    strangers = [
        (BookConfig(id=f"stranger_{first.lower()}", cls=first, size=STRANGER_SIZE), cell.classes[first].rgba),
        (
            BookConfig(id=f"stranger_{UNKNOWN_COLOR_CLASS}", cls=UNKNOWN_COLOR_CLASS, size=STRANGER_SIZE),
            UNKNOWN_COLOR_RGBA,
        ),
    ]
    return own + strangers


def _configure_robot(spec: mujoco.MjSpec, cell: CellConfig) -> None:
    for body in (b for b in spec.bodies if b.name.startswith("panda_")):
        body.gravcomp = 1.0  # the Franka controller compensates its own weight, not a payload's
        for i, geom in enumerate(body.geoms):
            geom.name = f"{body.name}_geom{i}"
            geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
            geom.rgba = HAND_RGBA if body.name in ("panda_hand", "panda_leftfinger", "panda_rightfinger") else LINK_RGBA

    limits = ROBOT_LIMITS[cell.robot]
    for name, kp, force, low, high in zip(ARM_JOINTS, ARM_KP, ARM_FORCE_LIMIT, limits.q_min, limits.q_max):
        joint = spec.joint(name)
        joint.range = (low, high)  # the Panda's URDF has the Panda's: the cell's robot may be an FR3
        joint.armature = ARM_ARMATURE
        joint.actgravcomp = True
        actuator = spec.add_actuator(name=arm_actuator(name), target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        # The target is shifted by kv/kp times the desired velocity (velocity feed-forward), so it may
        # leave the joint range by a little near the limits.
        actuator.set_to_position(kp=kp, kv=kp * ARM_KV_RATIO)
        actuator.ctrlrange = (low - 0.5, high + 0.5)
        actuator.forcerange = (-force, force)
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE

    for name in FINGER_JOINTS:
        finger = spec.joint(name)
        finger.armature = 0.01
        # A hard stop at "closed": the servo presses past it (GRIPPER_CTRL_MIN) and a soft limit would let
        # empty fingers cross to a negative width, which no real hand reports.
        finger.solref_limit = (0.002, 1.0)
        finger.solimp_limit = (0.95, 0.99, 0.001, 0.5, 2.0)
    for equality in spec.equalities:  # the URDF mimic: stiff, or the coupling stretches under load
        equality.solref = (0.005, 1.0)
        equality.solimp = (0.95, 0.99, 0.001, 0.5, 2.0)
    tendon = spec.add_tendon(name=FINGER_TENDON)
    for name in FINGER_JOINTS:
        tendon.wrap_joint(name, 0.5)
    gripper = spec.add_actuator(name=GRIPPER_ACTUATOR, target=FINGER_TENDON, trntype=mujoco.mjtTrn.mjTRN_TENDON)
    gripper.set_to_position(kp=GRIPPER_KP, kv=GRIPPER_KV)
    gripper.ctrlrange = (GRIPPER_CTRL_MIN, GRIPPER_HALF_STROKE)
    # The tendon force splits over both fingers: twice the grasp force gives that force at each pad.
    gripper.forcerange = (-2 * GRIPPER_MAX_FORCE, 2 * GRIPPER_MAX_FORCE)
    gripper.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE

    for finger, pad_name in zip(("panda_leftfinger", "panda_rightfinger"), PADS):
        pad = spec.body(finger).geoms[-1]  # the URDF's "rubber tip with which to grasp"
        pad.name = pad_name
        pad.solref = (0.004, 1.0)
        pad.condim = 4
        pad.priority = 1
        pad.friction = (PAD_FRICTION, 0.005, 0.0001)

    spec.body("panda_hand_tcp").add_site(name=TCP_SITE, size=(0.005, 0, 0))
    cam = cell.camera
    mount = spec.body(cam.mount_frame)
    camera = mount.add_camera(name=CAMERA, pos=cam.mount.xyz, quat=camera_quat(rpy_matrix(cam.mount.rpy)))
    camera.resolution = (cam.width, cam.height)
    camera.sensor_size = (cam.width * 1e-6, cam.height * 1e-6)  # 1 um pixels: focal and principal in pixels
    camera.focal_pixel = (cam.fx, cam.fy)
    # MuJoCo puts the principal point at (size/2 - 0.5 - principal_pixel) in OpenCV's pixel convention
    # (pixel centers at integers), measured on renders of the calibration board: this puts it at (cx, cy).
    camera.principal_pixel = (cam.width / 2 - 0.5 - cam.cx, cam.height / 2 - 0.5 - cam.cy)


def _add_world(spec: mujoco.MjSpec) -> None:
    world = spec.worldbody
    world.add_geom(
        name=FLOOR,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=(3.0, 3.0, 0.05),
        rgba=FLOOR_RGBA,
        contype=WORLD_CONTYPE,
        conaffinity=WORLD_CONAFFINITY,
    )
    spec.visual.headlight.ambient = (0.25, 0.25, 0.25)
    spec.visual.headlight.diffuse = (0.35, 0.35, 0.35)
    spec.visual.headlight.specular = (0.0, 0.0, 0.0)
    for name, pos, direction, diffuse in (
        (LIGHTS[0], (-0.5, 0.3, 2.0), (0.45, -0.15, -1.0), 0.55),
        (LIGHTS[1], (-0.5, -0.6, 1.2), (0.5, 0.5, -0.5), 0.25),
    ):
        world.add_light(
            name=name,
            type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
            pos=pos,
            dir=direction,
            diffuse=(diffuse, diffuse, diffuse),
            specular=(0.1, 0.1, 0.1),
            castshadow=False,  # software rendering: shadows would double the capture time
        )


def _add_shelf(spec: mujoco.MjSpec, cell: CellConfig) -> None:
    body = spec.worldbody.add_body(name=SHELF_BODY)
    for name, center, half in cell.shelf.boxes():
        body.add_geom(
            name=f"shelf_{name}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=center,
            size=half,
            rgba=SHELF_RGBA,
            friction=(0.5, 0.005, 0.0001),
            contype=WORLD_CONTYPE,
            conaffinity=WORLD_CONAFFINITY,
        )


def _add_calibration_board(spec: mujoco.MjSpec, board: CalibrationBoardConfig) -> None:
    """A plate with the ChArUco board printed on its face, as a texture the camera sees like paper."""
    image = charuco.board_image(board)
    texture = spec.add_texture(
        name=CALIBRATION_BOARD,
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=image.shape[1],
        height=image.shape[0],
        nchannel=3,
    )
    texture.data = np.repeat(image[:, :, None], 3, axis=2).tobytes()
    material = spec.add_material(name=CALIBRATION_BOARD, specular=0.0, shininess=0.0, reflectance=0.0)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = CALIBRATION_BOARD
    plate = charuco.plate_center(board)
    # A box's face shows a 2D texture with its first row at the face's +y edge and its first column at
    # -x: the plate's y runs against the board's, and its z out of the printed face.
    rotation = plate.rotation @ np.diag([1.0, -1.0, -1.0])
    body = spec.worldbody.add_body(name=CALIBRATION_BOARD, pos=plate.translation, quat=matrix_quat(rotation))
    body.add_geom(
        name=CALIBRATION_BOARD,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=charuco.plate_half_size(board),
        material=CALIBRATION_BOARD,
        contype=WORLD_CONTYPE,
        conaffinity=WORLD_CONAFFINITY,
    )


def _add_book(spec: mujoco.MjSpec, book: BookConfig, rgba: tuple[float, float, float, float]) -> None:
    thickness, depth, height = book.size
    body = spec.worldbody.add_body(name=book_body(book.id), pos=(0.0, 0.0, height / 2))
    body.add_freejoint(name=f"{book_body(book.id)}_free")
    body.add_geom(
        name=book_body(book.id),
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=(depth / 2, thickness / 2, height / 2),  # book frame: x into the shelf, y along the row, z up
        rgba=rgba,
        mass=book.mass,
        friction=(0.6, 0.005, 0.0001),
        contype=WORLD_CONTYPE,
        conaffinity=WORLD_CONAFFINITY,
    )
