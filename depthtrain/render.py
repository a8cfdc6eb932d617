"""How both depth-data generators render: vehicle/'s stereo rig, at sampled body poses.

The procedural styles (depthtrain.scenes: depthtrain's own worlds in a bare PyBullet client)
and the harness worlds (depthtrain.harness_data: vehicle/'s worlds in a ``Simulation``) share
everything below the world itself:

* the rig: a :class:`vehicle.rig.StereoRig` of a preset of fixtures/vehicle/rigs (its
  calibration is what the refinement in depthtrain.refinement reads);
* the poses: (position, yaw, pitch) by rejection sampling (:func:`sample_poses`): the generator
  proposes a pose from the poses so far, or refuses it (too close to an obstacle);
* the captures: both cameras of a pose rendered by ``StereoRig.render``; pixels at or beyond
  the generator's sky limit (:func:`sky_limit_m`) are marked invalid (depth 0).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from vehicle.rig import StereoFrame, StereoRig, depth_buffer_to_z

F64 = NDArray[np.float64]
Image = tuple[int, NDArray[np.uint8], NDArray[np.float32]]  # (camera id, rgb, z-depth)


class Pose(NamedTuple):
    """A body pose: position ENU, yaw about ENU z (0 = east), pitch about body y (+ = nose down)."""

    position_enu_m: F64
    yaw_rad: float
    pitch_rad: float


def sample_poses(n: int, max_tries: int, propose: Callable[[Sequence[Pose]], Pose | None]) -> list[Pose]:
    """Up to ``n`` poses from at most ``max_tries`` calls of ``propose(poses so far)``; a call that
    returns None (a refused pose) counts as a try."""
    poses: list[Pose] = []
    for _ in range(max_tries):
        if len(poses) >= n:
            break
        pose = propose(poses)
        if pose is not None:
            poses.append(pose)
    return poses


def sky_limit_m(rig: StereoRig, sky_buffer: float | None = None) -> float:
    """Depth (m) from which the rig's pixels count as sky: ``0.999 * far_m``, or, with
    ``sky_buffer``, the z-depth of the first float32 depth-buffer value >= ``sky_buffer`` where
    that is nearer (a pixel's buffer value is >= ``sky_buffer`` exactly when its depth is >= it:
    the conversion is strictly increasing on float32 buffer values near the far plane)."""
    near, far = rig.preset.near_m, rig.preset.far_m
    limit = far * 0.999
    if sky_buffer is not None:
        b = np.float32(sky_buffer)
        if float(b) < sky_buffer:
            b = np.nextafter(b, np.float32(2.0))
        limit = min(limit, float(depth_buffer_to_z(np.array([b], dtype=np.float32), near, far)[0]))
    return limit


def frame_images(frame: StereoFrame, sky_from_m: float) -> list[Image]:
    """(camera id, rgb, depth) of both cameras of a frame, depth 0 at or beyond ``sky_from_m``."""
    return [(cam.camera_id, cam.rgb, np.where(cam.depth >= sky_from_m, 0.0, cam.depth).astype(np.float32))
            for cam in (frame.left, frame.right)]
