"""Keyframe ego frame -> camera -> augmented image, through the ego pose at each image's timestamp.

The chain is mmdet3d's ``lidar2img`` with the keyframe's ego frame in place of the lidar: a point in the
keyframe's ego frame goes to the world (``world_from_ego`` at the keyframe), to the ego frame at the image's
exposure (``world_from_ego`` at the image timestamp, inverted), to the camera (the inverse extrinsic), then through
the intrinsics and the 2-D augmentation: ``image_from_ego @ [x, y, z, 1] = [u d, v d, d, 1]``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.geometry import invert_rigid, matrix_from_pose

F64 = NDArray[np.float64]


def camera_from_keyframe_ego(clip: Clip, frame_index: int) -> F64:
    """(C, 4, 4): camera <- keyframe ego for every camera of keyframe ``frame_index`` (metres). Cameras without a
    valid image use the keyframe pose (no time correction)."""
    rig, kf = clip.cameras, clip.keyframes
    world_from_kf = matrix_from_pose(kf.ego_translation_m[frame_index], kf.ego_rotation_wxyz[frame_index])
    valid = rig.image_valid[frame_index]
    t = np.where(valid[:, None], rig.image_ego_translation_m[frame_index], kf.ego_translation_m[frame_index])
    q = np.where(valid[:, None], rig.image_ego_rotation_wxyz[frame_index], kf.ego_rotation_wxyz[frame_index])
    img_ego_from_world = invert_rigid(matrix_from_pose(t, q))
    return np.asarray(invert_rigid(rig.ego_from_camera) @ img_ego_from_world @ world_from_kf)


def homogeneous_intrinsics(k: F64) -> F64:
    """(..., 3, 3) -> (..., 4, 4) with ``[u d, v d, d, 1]`` rows (the third row passes depth through)."""
    out = np.zeros((*k.shape[:-2], 4, 4))
    out[..., :2, :3] = k[..., :2, :3]
    out[..., 2, 2] = 1.0
    out[..., 3, 3] = 1.0
    return out


def image_from_ego(intrinsics_aug: F64, camera_from_ego: F64) -> F64:
    """(C, 4, 4) ``[u d, v d, d, 1] <- [x, y, z, 1]`` from the augmented (C, 3, 3) intrinsics (whose third row
    must be (0, 0, 1): the 2-D augmentation is affine) and (C, 4, 4) camera <- ego."""
    return np.asarray(homogeneous_intrinsics(intrinsics_aug) @ camera_from_ego)
