"""Turn one scene's streamed records into the arrays of a :class:`SceneUnit` (runs in the planning process)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from hipad_data.converters.nuscenes.units import CAMERA_ORDER, SceneProblem, SceneUnit

if TYPE_CHECKING:
    from hipad_data.converters.nuscenes.units import _Context


def assemble_unit(ctx: _Context, i: int, scene: dict[str, Any], maps: dict[str, Any], margin_m: float,
                  crop: Callable[..., Any]) -> SceneUnit:
    problems: list[SceneProblem] = list(ctx.problems.get(i, []))
    tr = str(ctx.table_root)
    samples = ctx.scene_samples[i]
    sample_us = np.array([ctx.all_samples[t]["timestamp"] for t in samples], dtype=np.int64)
    n = len(samples)
    d = ctx.sd[i]
    channel = np.array(d["channel"], dtype=str).reshape(-1)
    ts = np.array(d["timestamp"], dtype=np.int64).reshape(-1)
    ego_tok = np.array(d["ego_pose_token"], dtype=str).reshape(-1)
    tokens = np.array(d["token"], dtype=str).reshape(-1)
    is_key = np.array(d["is_key_frame"], dtype=bool).reshape(-1)
    sidx = np.array(d["sample_index"], dtype=np.int64).reshape(-1)

    def pose_of(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.zeros((len(rows), 3))
        q = np.tile([1.0, 0.0, 0.0, 0.0], (len(rows), 1))
        for j, r in enumerate(rows):
            pose = ctx.ego.get(ego_tok[r])
            if pose is None:
                problems.append(SceneProblem("dangling ego_pose token", f"{tr}/sample_data.json", tokens[r],
                                             "ego_pose_token"))
                continue
            t[j], q[j] = pose[1], pose[2]
        return t, q

    lidar = np.nonzero(channel == "LIDAR_TOP")[0]
    lidar = lidar[np.argsort(ts[lidar], kind="stable")]
    lidar_t, lidar_q = pose_of(lidar)
    key_lidar = np.full(n, -1, dtype=np.int64)
    for pos, r in enumerate(lidar):
        if is_key[r] and key_lidar[sidx[r]] < 0:
            key_lidar[sidx[r]] = pos
    for s in np.nonzero(key_lidar < 0)[0]:
        problems.append(SceneProblem("sample has no LIDAR_TOP keyframe", f"{tr}/sample.json", samples[s], "data"))
    lidar_calib = None
    cs_tokens = {d["calibrated_sensor_token"][r] for r in lidar}
    if len(cs_tokens) > 1:
        problems.append(SceneProblem("LIDAR_TOP calibration changes within the scene", f"{tr}/sample_data.json",
                                     scene["name"], "calibrated_sensor_token"))
    if lidar.size:
        c = ctx.calib[d["calibrated_sensor_token"][lidar[0]]]
        lidar_calib = (tuple(c["translation"]), tuple(c["rotation"]))

    present = set(channel[channel != "LIDAR_TOP"].tolist())
    cams = tuple([c for c in CAMERA_ORDER if c in present] + sorted(present - set(CAMERA_ORDER)))
    nc = len(cams)
    img_path = np.full((n, nc), "", dtype=object)
    img_us = np.zeros((n, nc), np.int64)
    img_valid = np.zeros((n, nc), bool)
    img_rows = np.full((n, nc), -1, np.int64)
    cam_t, cam_q, cam_k = np.zeros((nc, 3)), np.tile([1.0, 0, 0, 0], (nc, 1)), np.zeros((nc, 3, 3))
    cam_size = np.zeros((nc, 2), np.int32)
    for ci, cam in enumerate(cams):
        rows = np.nonzero((channel == cam) & is_key)[0]
        cs = {d["calibrated_sensor_token"][r] for r in rows}
        if len(cs) > 1:
            problems.append(SceneProblem(f"{cam} calibration changes within the scene", f"{tr}/sample_data.json",
                                         scene["name"], "calibrated_sensor_token"))
        c = ctx.calib[d["calibrated_sensor_token"][rows[0]]]
        cam_t[ci], cam_q[ci] = c["translation"], c["rotation"]
        k = np.asarray(c.get("camera_intrinsic") or [], dtype=np.float64)
        if k.shape != (3, 3):
            problems.append(SceneProblem("camera_intrinsic must be 3x3", f"{tr}/calibrated_sensor.json",
                                         c["token"], "camera_intrinsic"))
        else:
            cam_k[ci] = k
        cam_size[ci] = (d["width"][rows[0]], d["height"][rows[0]])
        for r in rows:
            if img_rows[sidx[r], ci] < 0:
                img_rows[sidx[r], ci] = r
    flat = img_rows.reshape(-1)
    have = flat >= 0
    img_t = np.zeros((n * nc, 3))
    img_q = np.tile([1.0, 0.0, 0.0, 0.0], (n * nc, 1))
    img_t[have], img_q[have] = pose_of(flat[have])
    img_valid = img_rows >= 0
    img_us[img_valid] = ts[img_rows[img_valid]]
    img_path[img_valid] = np.array(d["filename"], dtype=object)[img_rows[img_valid]]

    ann = _annotation_columns(ctx, i, problems)
    cropped = None
    loc = ctx.location_of(scene)
    if loc in maps and len(lidar_t):
        cropped = crop(maps[loc], lidar_t[:, :2], margin_m)
    log = ctx.logs[scene["log_token"]]
    attributes = {"scene_token": scene["token"], "description": str(scene.get("description", "")),
                  "log_token": log["token"], "logfile": str(log.get("logfile", "")),
                  "vehicle": str(log.get("vehicle", "")), "date_captured": str(log.get("date_captured", ""))}
    return SceneUnit(
        clip_id=f"nuscenes-{scene['name']}", version=ctx.version, dataroot=str(ctx.root), scene_name=scene["name"],
        location=loc, split=ctx.scene_split(scene["name"]), attributes=attributes,
        sample_token=np.array(samples, dtype=str).reshape(-1), sample_us=sample_us,
        lidar_token=tokens[lidar], lidar_ego_token=ego_tok[lidar], lidar_us=ts[lidar], lidar_t=lidar_t,
        lidar_q=lidar_q, key_lidar=key_lidar, lidar_calib=lidar_calib, cam_names=cams, cam_calib_t=cam_t,
        cam_calib_q=cam_q, cam_k=cam_k, cam_size=cam_size, img_path=img_path.astype(str).reshape(n, nc),
        img_us=img_us, img_valid=img_valid, img_t=img_t.reshape(n, nc, 3), img_q=img_q.reshape(n, nc, 4),
        ann=ann, map=cropped, problems=tuple(problems))


def _annotation_columns(ctx: _Context, i: int, problems: list[SceneProblem]) -> dict[str, np.ndarray]:
    file = f"{ctx.table_root}/sample_annotation.json"
    c = ctx.ann[i]
    m = len(c["token"])
    numbers = np.frombuffer(c["numbers"], dtype=np.float64) if m else np.zeros(0)
    if numbers.size != 10 * m:
        problems.append(SceneProblem("translation, size and rotation must have 3, 3 and 4 numbers", file,
                                     c["token"][0] if m else "", "translation"))
        numbers = np.zeros(10 * m)
    numbers = numbers.reshape(m, 10)
    sample_index = np.array(c["sample_index"], dtype=np.int64)
    order = np.argsort(sample_index, kind="stable")
    tokens = [c["token"][k] for k in order]
    row_of = {t: k for k, t in enumerate(tokens)}
    instances = ctx.instance_index()
    categories = ctx.category_names()
    attributes = ctx.attribute_names()
    category, attribute = [], []
    prev, nxt = np.full(m, -1, np.int64), np.full(m, -1, np.int64)
    for k, src in enumerate(order):
        tok = tokens[k]
        inst = instances.get(c["instance"][src])
        name = None
        if inst is None:
            problems.append(SceneProblem("dangling instance token", file, tok, "instance_token"))
        else:
            name = categories.get(inst["category_token"])
            if name is None:
                problems.append(SceneProblem("dangling category token", f"{ctx.table_root}/instance.json",
                                             inst["token"], "category_token"))
        category.append(name or "")
        attr_tokens = c["attribute_tokens"][src]
        if len(attr_tokens) > 1:
            problems.append(SceneProblem("more than one attribute (the devkit rejects this too)", file, tok,
                                         "attribute_tokens"))
        attr = attributes.get(attr_tokens[0]) if attr_tokens else ""
        if attr is None:
            problems.append(SceneProblem("dangling attribute token", file, tok, "attribute_tokens"))
        attribute.append(attr or "")
        for key, arr in (("prev", prev), ("next", nxt)):
            link = c[key][src]
            if link:
                j = row_of.get(link)
                if j is None:
                    problems.append(SceneProblem(f"dangling {key} token", file, tok, key))
                else:
                    arr[k] = j

    def col(name: str, dtype: type | str) -> np.ndarray:
        return np.array([c[name][k] for k in order], dtype=dtype).reshape(-1)

    numbers = numbers[order]
    return {"token": np.array(tokens, dtype=str).reshape(-1), "instance": col("instance", str),
            "category": np.array(category, dtype=str).reshape(-1),
            "attribute": np.array(attribute, dtype=str).reshape(-1),
            "visibility": col("visibility", str), "sample_index": sample_index[order],
            "translation": np.ascontiguousarray(numbers[:, 0:3]), "size_wlh": np.ascontiguousarray(numbers[:, 3:6]),
            "rotation": np.ascontiguousarray(numbers[:, 6:10]), "num_lidar_pts": col("num_lidar_pts", np.int64),
            "num_radar_pts": col("num_radar_pts", np.int64), "prev": prev, "next": nxt}
