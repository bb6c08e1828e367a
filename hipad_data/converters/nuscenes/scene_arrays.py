"""In the worker: turn one :class:`SceneUnit`'s Arrow rows into the arrays a clip is built from."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import NDArray

from hipad_data.converters.nuscenes.units import SceneProblem, SceneUnit
from hipad_data.errors import HipadInputError

#: Camera order of the unified rig (the order mmdet3d-style pipelines use).
CAMERA_ORDER = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")


@dataclass(frozen=True)
class SceneArrays:
    """One scene's tables as arrays (S samples, L LIDAR_TOP sweeps, C cameras): times in microseconds as
    nuScenes stores them, poses in its global frame (metres, quaternions w, x, y, z)."""

    sample_token: NDArray[np.str_]  # (S,)
    sample_us: NDArray[np.int64]  # (S,)
    lidar_ego_token: NDArray[np.str_]  # (L,) ego_pose tokens of the LIDAR_TOP chain, by time
    lidar_us: NDArray[np.int64]
    lidar_t: NDArray[np.float64]  # (L, 3)
    lidar_q: NDArray[np.float64]  # (L, 4)
    lidar_path: NDArray[np.str_]  # (L,) file names (relative to the dataroot)
    key_lidar: NDArray[np.int64]  # (S,) index of each sample's LIDAR_TOP keyframe in the chain
    lidar_calib: tuple[NDArray[np.float64], NDArray[np.float64]] | None
    cam_names: tuple[str, ...]
    cam_calib_t: NDArray[np.float64]  # (C, 3)
    cam_calib_q: NDArray[np.float64]  # (C, 4)
    cam_k: NDArray[np.float64]  # (C, 3, 3)
    cam_size: NDArray[np.int32]  # (C, 2)
    img_path: NDArray[np.str_]  # (S, C)
    img_us: NDArray[np.int64]  # (S, C)
    img_valid: NDArray[np.bool_]  # (S, C)
    img_t: NDArray[np.float64]  # (S, C, 3)
    img_q: NDArray[np.float64]  # (S, C, 4)
    ann: dict[str, NDArray[Any]]


def _np(col: pa.ChunkedArray | pa.Array) -> NDArray[Any]:
    return np.asarray(col.to_numpy() if isinstance(col, pa.ChunkedArray) else col.to_numpy(zero_copy_only=False))


def _numbers(col: pa.ChunkedArray, width: int) -> NDArray[np.float64]:
    arr = col.combine_chunks()
    return np.asarray(arr.flatten().to_numpy(zero_copy_only=False), dtype=np.float64).reshape(-1, width)


def _strings(col: pa.ChunkedArray) -> NDArray[np.str_]:
    return np.asarray(col.to_numpy(), dtype=str).reshape(-1)


def assemble(u: SceneUnit) -> SceneArrays:
    """Raise the scene's first problem (naming file, record and field) or return its arrays."""
    if u.problems:
        raise u.problems[0].error()
    sd_file, ann_file = f"{u.table_root}/sample_data.json", f"{u.table_root}/sample_annotation.json"
    n = len(u.sample_token)
    sd = u.sample_data
    channel = _strings(sd.column("channel"))
    ts = _np(sd.column("timestamp")).astype(np.int64)
    key = _np(sd.column("is_key_frame")).astype(bool)
    sidx = _np(sd.column("sample_index")).astype(np.int64)
    cs_tok = _strings(sd.column("calibrated_sensor_token"))
    ego_t, ego_q = _numbers(sd.column("ego_translation"), 3), _numbers(sd.column("ego_rotation"), 4)

    lidar = np.nonzero(channel == "LIDAR_TOP")[0]
    lidar = lidar[np.argsort(ts[lidar], kind="stable")]
    key_lidar = np.full(n, -1, np.int64)
    for pos, r in enumerate(lidar):
        if key[r] and key_lidar[sidx[r]] < 0:
            key_lidar[sidx[r]] = pos
    if (key_lidar < 0).any():
        s = int(np.nonzero(key_lidar < 0)[0][0])
        raise HipadInputError("sample has no LIDAR_TOP keyframe", file=f"{u.table_root}/sample.json",
                              record=u.sample_token[s], field="data")
    lidar_calib = None
    if lidar.size:
        if len(set(cs_tok[lidar])) > 1:
            raise HipadInputError("LIDAR_TOP calibration changes within the scene", file=sd_file,
                                  record=u.scene_name, field="calibrated_sensor_token")
        c = u.calibration[cs_tok[lidar[0]]]
        lidar_calib = (np.asarray(c["translation"], np.float64), np.asarray(c["rotation"], np.float64))

    present = set(channel[channel != "LIDAR_TOP"].tolist())
    cams = tuple([c for c in CAMERA_ORDER if c in present] + sorted(present - set(CAMERA_ORDER)))
    nc = len(cams)
    rows = np.full((n, nc), -1, np.int64)
    cam_t, cam_q, cam_k = np.zeros((nc, 3)), np.tile([1.0, 0, 0, 0], (nc, 1)), np.zeros((nc, 3, 3))
    cam_size = np.zeros((nc, 2), np.int32)
    width, height = _np(sd.column("width")), _np(sd.column("height"))
    for ci, cam in enumerate(cams):
        mine = np.nonzero((channel == cam) & key)[0]
        if len(set(cs_tok[mine])) > 1:
            raise HipadInputError(f"{cam} calibration changes within the scene", file=sd_file, record=u.scene_name,
                                  field="calibrated_sensor_token")
        c = u.calibration[cs_tok[mine[0]]]
        cam_t[ci], cam_q[ci] = c["translation"], c["rotation"]
        try:
            k = np.asarray(c.get("camera_intrinsic") or [], dtype=np.float64)
        except (TypeError, ValueError):  # "k", [[1, "a"], ...], ragged rows
            k = np.zeros(0)
        if k.shape != (3, 3) or not np.isfinite(k).all():
            raise HipadInputError(f"camera_intrinsic must be a 3x3 matrix of finite numbers, got "
                                  f"{c.get('camera_intrinsic')!r}", file=f"{u.table_root}/calibrated_sensor.json",
                                  record=c["token"], field="camera_intrinsic")
        cam_k[ci] = k
        cam_size[ci] = (width[mine[0]], height[mine[0]])
        for r in mine[::-1]:  # the first record of a sample wins
            rows[sidx[r], ci] = r
    valid = rows >= 0
    img_t = np.zeros((n, nc, 3))
    img_q = np.tile([1.0, 0.0, 0.0, 0.0], (n, nc, 1))
    img_us = np.zeros((n, nc), np.int64)
    img_path = np.full((n, nc), "", dtype=object)
    img_t[valid], img_q[valid], img_us[valid] = ego_t[rows[valid]], ego_q[rows[valid]], ts[rows[valid]]
    img_path[valid] = _strings(sd.column("filename"))[rows[valid]]
    return SceneArrays(
        sample_token=np.asarray(u.sample_token, dtype=str).reshape(-1),
        sample_us=np.asarray(u.sample_us, dtype=np.int64).reshape(-1),
        lidar_ego_token=_strings(sd.column("ego_pose_token"))[lidar] if lidar.size else np.zeros(0, "<U1"),
        lidar_us=ts[lidar], lidar_t=ego_t[lidar], lidar_q=ego_q[lidar],
        lidar_path=_strings(sd.column("filename"))[lidar] if lidar.size else np.zeros(0, "<U1"), key_lidar=key_lidar,
        lidar_calib=lidar_calib, cam_names=cams, cam_calib_t=cam_t, cam_calib_q=cam_q, cam_k=cam_k,
        cam_size=cam_size, img_path=img_path.astype(str).reshape(n, nc), img_us=img_us, img_valid=valid,
        img_t=img_t, img_q=img_q, ann=_annotation_columns(u.annotations, ann_file))


def _annotation_columns(ann: pa.Table, file: str) -> dict[str, NDArray[Any]]:
    order = pc.sort_indices(ann, [("sample_index", "ascending")])  # stable: file order within a sample
    ann = ann.take(order)
    tokens = ann.column("token").combine_chunks()
    checks = (("category", "dangling instance token (or its category token)", "instance_token"),
              ("attribute", "dangling attribute token", "attribute_tokens"))
    for col, reason, fld in checks:
        missing = pc.is_null(ann.column(col))
        if pc.any(missing).as_py():
            row = int(pc.index(missing, True).as_py())
            raise SceneProblem(reason, file, str(tokens[row].as_py()), fld).error()
    many = pc.greater(ann.column("n_attributes"), 1)
    if pc.any(many).as_py():
        row = int(pc.index(many, True).as_py())
        raise SceneProblem("more than one attribute (the devkit rejects this too)", file, str(tokens[row].as_py()),
                           "attribute_tokens").error()
    links = {}
    for key in ("prev", "next"):
        col = ann.column(key).combine_chunks()
        idx = pc.index_in(col, value_set=tokens)
        dangling = pc.and_(pc.not_equal(col, ""), pc.is_null(idx))
        if pc.any(dangling).as_py():
            row = int(pc.index(dangling, True).as_py())
            raise SceneProblem(f"dangling {key} token", file, str(tokens[row].as_py()), key).error()
        links[key] = np.asarray(pc.fill_null(idx, -1).to_numpy(zero_copy_only=False), np.int64)
    return {"token": _strings(ann.column("token")), "instance": _strings(ann.column("instance_token")),
            "category": _strings(ann.column("category")), "attribute": _strings(ann.column("attribute")),
            "visibility": _strings(ann.column("visibility_token")),
            "sample_index": _np(ann.column("sample_index")).astype(np.int64),
            "translation": _numbers(ann.column("translation"), 3), "size_wlh": _numbers(ann.column("size"), 3),
            "rotation": _numbers(ann.column("rotation"), 4),
            "num_lidar_pts": _np(ann.column("num_lidar_pts")).astype(np.int64),
            "num_radar_pts": _np(ann.column("num_radar_pts")).astype(np.int64),
            "prev": links["prev"], "next": links["next"]}
