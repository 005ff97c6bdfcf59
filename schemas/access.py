"""Who may do what on which key: the cell's access rights, in one table beside its keys (schemas/keys.py).

Each service publishes, subscribes to, serves (a queryable) and asks (queries) only the keys listed
here; `sonrt secure init` turns the table into the router's access control (default deny), which the
router enforces on every message. Every service declares its own liveliness token and watches the
others'. The `operator` (the person, the evaluation, the tests) may do everything in the cell,
including the simulator's own keys (truth, reset, disturb, fault), which no service may touch.

Names are `Keys` properties, so a renamed key changes the rights with it.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.keys import SERVICES, Keys

OPERATOR = "operator"


@dataclass(frozen=True)
class Rights:
    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    serves: tuple[str, ...] = ()
    asks: tuple[str, ...] = ()


RIGHTS: dict[str, Rights] = {
    "sim_arm": Rights(
        publishes=("arm_state", "camera_frames"),
        serves=(
            "arm_execute",
            "arm_stop",
            "gripper_move",
            "gripper_grasp",
            "camera_capture",
            "sim_reset",
            "sim_truth",
            "sim_disturb",
            "sim_fault",
        ),
    ),
    "perception": Rights(
        publishes=("perception_detections", "perception_masks", "perception_board_observations"),
        subscribes=("calibration_changes",),
        serves=(
            "perception_scan",
            "perception_shelf",
            "perception_board",
            "perception_calibration_solve",
            "perception_frame",
        ),
        asks=("camera_capture", "calibration_in_force"),
    ),
    "sorter": Rights(serves=("sorter_plan",)),
    "motion": Rights(
        publishes=("motion_trajectories",),
        subscribes=("arm_state", "calibration_changes"),
        serves=("motion_plan", "motion_execute", "motion_stop", "motion_calibration_views"),
        # only motion may move the arm
        asks=("arm_execute", "arm_stop", "gripper_move", "gripper_grasp", "calibration_in_force"),
    ),
    "executive": Rights(
        publishes=("executive_events", "calibration_changes"),
        subscribes=("arm_state",),
        # only the executive may ask motion to execute; it opens the hand itself after a failed place
        asks=(
            "sorter_plan",
            "perception_scan",
            "perception_board",
            "perception_calibration_solve",
            "motion_execute",
            "motion_stop",
            "motion_calibration_views",
            "gripper_move",
            "perception_frame",  # the operator console's camera images
            "recorder_recording",  # GET /jobs/{id}/recording
        ),
        # what the fleet API asks; the mount in force, for the services that follow it
        serves=("executive_status", "executive_sort", "executive_jobs", "executive_cancel", "calibration_in_force"),
    ),
    "recorder": Rights(
        subscribes=(
            "arm_state",
            "camera_frames",
            "perception_detections",
            "perception_masks",
            "perception_board_observations",
            "motion_trajectories",
            "executive_events",
            "calibration_changes",
        ),
        asks=("perception_shelf", "calibration_in_force"),
        serves=("recorder_recording",),
    ),
}
assert set(RIGHTS) == set(SERVICES), "every service has its rights"

# The fleet API (services/fleet): it asks every cell's executive and follows every cell's events.
FLEET_USER = "fleet"
FLEET_RIGHTS = Rights(
    subscribes=("executive_events",), asks=("executive_status", "executive_sort", "executive_jobs", "executive_cancel")
)


def keys_of(keys: Keys, names: tuple[str, ...]) -> list[str]:
    return [getattr(keys, name) for name in names]
