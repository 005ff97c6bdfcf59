"""The wrist camera: RGB-D captures rendered only when asked, degraded as a D415's are (color noise,
depth noise growing with depth squared, holes, range), at the real mount and intrinsics, faults
included. A mixin of `Simulator`."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from schemas.arm import CameraFrame, CameraIntrinsics, CaptureRequest
from services.sim_arm import scene
from sonrt.transforms import rpy_matrix


class Camera:
    def camera_intrinsics(self) -> CameraIntrinsics:
        return self.cell.camera.intrinsics

    def frame_lost(self) -> bool:
        """Whether this capture request is one an injected fault loses (counting it down)."""
        if self._faults.lose_frames <= 0:
            return False
        self._faults.lose_frames -= 1
        return True

    def capture(self, req: CaptureRequest) -> CameraFrame:
        """The next frame of the stream: time passes for one frame period first, the arm holding, as a real
        camera's capture waits for a frame exposed after the request."""
        cam = self.cell.camera
        self.idle(self.settings.camera_frame_period_s)
        # After a step MuJoCo's poses are the step's start: computed again, the image shows the arm at the
        # frame's q (an arm still settling is otherwise a step's motion away from it).
        mujoco.mj_forward(self.model, self.data)
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, cam.height, cam.width)
        renderer = self._renderer
        renderer.update_scene(self.data, camera=self._camera)
        rgb = self._degrade_color(renderer.render())
        depth_bytes = None
        if req.depth:
            renderer.enable_depth_rendering()
            try:
                renderer.update_scene(self.data, camera=self._camera)
                depth = self._degrade_depth(renderer.render().astype(np.float32))
            finally:
                renderer.disable_depth_rendering()
            depth_bytes = depth.tobytes()
        self._frame_id += 1
        return CameraFrame(
            intrinsics=self.camera_intrinsics(),
            rgb=np.ascontiguousarray(rgb, dtype=np.uint8).tobytes(),
            depth=depth_bytes,
            q=self._arm_q().tolist(),
            sim_time=self.sim_time,
            stamp=self.sim_time,  # the simulator's clock is the cell's: its arm states' host_offset is 0
            frame_id=self._frame_id,
            frame_period_s=self.settings.camera_frame_period_s,
            exposure_s=self.settings.camera_exposure_s,
        )

    def _degrade_color(self, rgb: np.ndarray) -> np.ndarray:
        """Sensor noise on each color channel, as a real camera's image has."""
        noise = self.settings.rgb_noise
        if noise <= 0:
            return rgb
        noisy = rgb + self._noise_rng.standard_normal(rgb.shape, dtype=np.float32) * noise
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)

    def _degrade_depth(self, depth: np.ndarray) -> np.ndarray:
        """Stereo-like depth: noise growing with depth squared, holes, nothing outside the working range."""
        cam = self.cell.camera
        noise = self.settings.depth_noise + self._faults.depth_noise
        if self._faults.noise_burst_frames > 0:  # a burst: a reflection, sunlight through a window
            self._faults.noise_burst_frames -= 1
            noise += self._faults.noise_burst_depth
        if noise > 0:
            depth = depth + self._noise_rng.normal(0.0, 1.0, depth.shape).astype(np.float32) * noise * depth**2
        holes = self.settings.depth_hole_fraction
        if holes > 0:  # holes come in blobs, as stereo matching fails on patches, not on single pixels
            coarse = self._noise_rng.random((depth.shape[0] // 8 + 1, depth.shape[1] // 8 + 1)) < holes
            mask = np.kron(coarse, np.ones((8, 8), dtype=bool))[: depth.shape[0], : depth.shape[1]]
            depth = np.where(mask, 0.0, depth)
        return np.where((depth >= cam.depth_min) & (depth <= cam.depth_max), depth, 0.0).astype(np.float32)

    @property
    def _camera_mount(self) -> pin.SE3:
        """The real optical frame in the mount frame: position nominal + offset, orientation R(offset) R(nominal)."""
        cam, faults = self.cell.camera, self._faults
        rotation = rpy_matrix(faults.camera_mount_offset_rpy) @ rpy_matrix(cam.mount.rpy)
        return pin.SE3(rotation, np.add(cam.mount.xyz, faults.camera_mount_offset_xyz))

    def _apply_camera_faults(self) -> None:
        """The rendered camera sits at the real mount, with the real intrinsics; the config keeps the nominal
        ones others read. Intrinsics are in sensor metres of 1 um pixels, the principal point's sign is
        MuJoCo's (see scene.py)."""
        mount, f = self._camera_mount, self._faults
        self.model.cam_pos[self._camera] = mount.translation
        self.model.cam_quat[self._camera] = scene.camera_quat(mount.rotation)
        focal, principal = self._nominal_intrinsic[:2], self._nominal_intrinsic[2:]
        self.model.cam_intrinsic[self._camera] = np.concatenate(
            [focal * f.camera_focal_scale, principal - np.array(f.camera_principal_offset_px) * 1e-6]
        )
