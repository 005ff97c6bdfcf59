"""Every Zenoh key expression of the cell, in one place: `sonrt/<cell>/<service>/<name>`.

Services and tools build keys only through `Keys`, so a renamed key changes here alone.
"""

from __future__ import annotations

from dataclasses import dataclass

SERVICES = ("sim_arm", "perception", "sorter", "motion", "executive", "recorder")
# A fleet runs these once per cell (the arm, its camera's perception, the executive) ...
CELL_SERVICES = ("sim_arm", "perception", "executive")
# ... and these once for every cell, or as a pool (stateless given a cell's config; see sonrt.fleet).
SHARED_SERVICES = ("sorter", "motion", "recorder")


ANY_CELL = "*"  # Keys(ANY_CELL): every cell's keys, for a shared service or the fleet API
FLEET_API = "sonrt/@fleet/api/alive"  # the fleet API's liveliness token: '@fleet' matches no cell's wildcard


def fleet_stats(service: str, pool_index: int) -> str:
    """A shared service's load figures (StatsQuery -> ServiceStats)."""
    return f"sonrt/@fleet/{service}/{pool_index}/stats"


@dataclass(frozen=True)
class Keys:
    cell: str = "cell1"

    def key(self, service: str, name: str) -> str:
        return f"sonrt/{self.cell}/{service}/{name}"

    def alive(self, service: str) -> str:
        """Liveliness token each running service declares."""
        return self.key(service, "alive")

    @property
    def alive_any(self) -> str:
        return f"sonrt/{self.cell}/*/alive"

    @staticmethod
    def cell_of(key: str) -> str:
        """The cell id in a key of the cell, `sonrt/<cell>/...`."""
        return key.split("/", 2)[1]

    # sorter
    @property
    def sorter_plan(self) -> str:
        return self.key("sorter", "plan")

    # sim_arm: the robot's interface (what a real arm driver offers)
    @property
    def arm_state(self) -> str:
        return self.key("sim_arm", "state")

    @property
    def arm_execute(self) -> str:
        return self.key("sim_arm", "execute")

    @property
    def arm_stop(self) -> str:
        """Stop the trajectory in flight where the arm is (as libfranka's stop); answered at once."""
        return self.key("sim_arm", "stop")

    @property
    def gripper_move(self) -> str:
        return self.key("sim_arm", "gripper/move")

    @property
    def gripper_grasp(self) -> str:
        return self.key("sim_arm", "gripper/grasp")

    @property
    def camera_capture(self) -> str:
        return self.key("sim_arm", "camera/capture")

    @property
    def camera_frames(self) -> str:
        """Every captured frame, published as a camera driver streams it (the recorder taps it)."""
        return self.key("sim_arm", "camera/frames")

    # sim: the simulator's own interface (sim only; no other service may use it)
    @property
    def sim_reset(self) -> str:
        return self.key("sim", "reset")

    @property
    def sim_truth(self) -> str:
        return self.key("sim", "truth")

    @property
    def sim_disturb(self) -> str:
        return self.key("sim", "disturb")

    @property
    def sim_fault(self) -> str:
        return self.key("sim", "fault")

    # perception
    @property
    def perception_detections(self) -> str:
        return self.key("perception", "detections")

    @property
    def perception_scan(self) -> str:
        return self.key("perception", "scan")

    @property
    def perception_shelf(self) -> str:
        return self.key("perception", "shelf")

    @property
    def perception_board(self) -> str:
        """Capture a frame and find the calibration board in it (BoardRequest -> BoardObservation)."""
        return self.key("perception", "board")

    @property
    def perception_board_observations(self) -> str:
        """Every board observation, for the recorder."""
        return self.key("perception", "board_observations")

    @property
    def perception_calibration_solve(self) -> str:
        """Hand-eye calibration from board observations (CalibrationSolveRequest -> CalibrationSolveReply)."""
        return self.key("perception", "calibration/solve")

    @property
    def perception_masks(self) -> str:
        """Segmentation masks per frame, for the recorder."""
        return self.key("perception", "masks")

    @property
    def perception_frame(self) -> str:
        """The latest frame of one shelf row with its detections drawn on it (RowFrameRequest -> RowFrameReply)."""
        return self.key("perception", "frame")

    # motion
    @property
    def motion_plan(self) -> str:
        return self.key("motion", "plan")

    @property
    def motion_stop(self) -> str:
        """Stop the primitive in flight: no further step starts and the arm's trajectory is stopped."""
        return self.key("motion", "stop")

    @property
    def motion_calibration_views(self) -> str:
        return self.key("motion", "calibration_views")

    @property
    def motion_execute(self) -> str:
        return self.key("motion", "execute")

    @property
    def motion_trajectories(self) -> str:
        """Every trajectory motion sends to the arm, planned samples included (the recorder taps it)."""
        return self.key("motion", "trajectories")

    # executive
    @property
    def executive_events(self) -> str:
        return self.key("executive", "events")

    @property
    def calibration_changes(self) -> str:
        """A new camera mount in force (CalibrationChanged), announced by the executive."""
        return self.key("executive", "calibration")

    @property
    def calibration_in_force(self) -> str:
        """The camera mount in force now (-> CalibrationChanged), for a service that starts after the announcement."""
        return self.key("executive", "calibration_in_force")

    @property
    def executive_status(self) -> str:
        """The cell's status as its executive sees it (StatusQuery -> CellStatus), for the fleet API."""
        return self.key("executive", "status")

    @property
    def executive_sort(self) -> str:
        """Start a sort job (SortRequest -> JobAccepted), as `POST /sort` of the cell's REST API does."""
        return self.key("executive", "sort")

    @property
    def executive_jobs(self) -> str:
        """The cell's jobs, newest first (JobsQuery -> JobList)."""
        return self.key("executive", "jobs")

    @property
    def executive_cancel(self) -> str:
        """Cancel a job of the cell (JobRef -> JobRecord)."""
        return self.key("executive", "cancel")

    # recorder
    @property
    def recorder_recording(self) -> str:
        """A job's recording, in chunks (RecordingRequest -> RecordingChunk): no folder shared across hosts."""
        return self.key("recorder", "recording")
