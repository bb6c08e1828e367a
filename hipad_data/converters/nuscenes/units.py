"""Plan a nuScenes conversion: select scenes first, then read the large tables once and slice them per scene.

The result is one small, picklable :class:`SceneUnit` per scene holding exactly the records it needs as numpy
arrays, so workers never touch the 1.4 GB of JSON. Problems that concern one scene (a dangling token inside it)
travel with its unit and fail only that clip; problems with a whole file fail the run before anything is written.
"""

from __future__ import annotations

import hashlib
from array import array
from collections import defaultdict
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.converters.nuscenes.map_layers import CroppedMap, crop_map, prepare_map
from hipad_data.converters.nuscenes.splits import scene_split_name, split_scenes
from hipad_data.converters.nuscenes.tables import TABLES, iter_records, load_table, table_path
from hipad_data.errors import HipadInputError
from hipad_data.version import __version__

#: Camera order of the unified rig (the order mmdet3d-style pipelines use).
CAMERA_ORDER = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")
DEFAULT_MAP_MARGIN_M = 60.0


@dataclass(frozen=True)
class SceneProblem:
    reason: str
    file: str
    record: str
    field: str

    def error(self) -> HipadInputError:
        return HipadInputError(self.reason, file=self.file, record=self.record, field=self.field)


@dataclass(frozen=True, eq=False)
class SceneUnit:
    """Everything the converter needs for one scene (arrays indexed by sample, LIDAR_TOP sweep, camera, box)."""

    clip_id: str
    version: str
    dataroot: str
    scene_name: str
    location: str
    split: str
    attributes: dict[str, str]
    sample_token: NDArray[np.str_]  # (S,)
    sample_us: NDArray[np.int64]  # (S,)
    lidar_token: NDArray[np.str_]  # (L,) the LIDAR_TOP sample_data chain, by time
    lidar_ego_token: NDArray[np.str_]  # (L,) its ego_pose tokens
    lidar_us: NDArray[np.int64]
    lidar_t: NDArray[np.float64]  # (L, 3) world_from_ego translation
    lidar_q: NDArray[np.float64]  # (L, 4)
    key_lidar: NDArray[np.int64]  # (S,) index of each sample's LIDAR_TOP keyframe in the chain
    lidar_calib: tuple[tuple[float, ...], tuple[float, ...]] | None  # ego_from_lidar (t, q)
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
    ann: dict[str, NDArray[Any]]  # box columns, see ``_annotation_columns``
    map: CroppedMap | None
    problems: tuple[SceneProblem, ...] = ()
    fingerprint: str = field(default="")


def _fingerprint(unit: SceneUnit, options: str) -> str:
    h = hashlib.blake2b(digest_size=16)
    h.update(f"{__version__};{options}".encode())
    for f in fields(unit):
        v = getattr(unit, f.name)
        if f.name in ("fingerprint", "dataroot"):
            continue
        if isinstance(v, np.ndarray):
            h.update(v.tobytes())
        elif isinstance(v, dict):
            for k in sorted(v):
                h.update(k.encode())
                h.update(v[k].tobytes() if isinstance(v[k], np.ndarray) else str(v[k]).encode())
        elif isinstance(v, CroppedMap):
            for g in fields(v):
                h.update(getattr(v, g.name).tobytes())
        else:
            h.update(repr(v).encode())
    return h.hexdigest()


def select_scenes(version: str, table_root: Path, scenes_table: list[dict[str, Any]], split: str | None,
                  names: list[str] | None) -> list[dict[str, Any]]:
    by_name = {s["name"]: s for s in scenes_table}
    wanted = list(by_name)
    if split:
        allowed = set(split_scenes(version, table_root, split))
        wanted = [n for n in wanted if n in allowed]
    if names:
        unknown = [n for n in names if n not in by_name]
        if unknown:
            raise HipadInputError(f"unknown scene(s) {', '.join(unknown)}", file=str(table_root / "scene.json"),
                                  field="--scenes")
        keep = set(names)
        wanted = [n for n in wanted if n in keep]
    return [by_name[n] for n in wanted]


def plan_units(dataroot: str | Path, version: str, *, split: str | None = None, scenes: list[str] | None = None,
               map_margin_m: float = DEFAULT_MAP_MARGIN_M, with_map: bool = True) -> list[SceneUnit]:
    root = Path(dataroot)
    table_root = root / version
    if not table_root.is_dir():
        raise HipadInputError(f"no table folder for version {version}", file=str(table_root))
    for name in TABLES:
        table_path(table_root, name)
    small = {n: load_table(table_root, n) for n in ("category", "attribute", "sensor", "calibrated_sensor", "log",
                                                    "scene", "instance", "sample", "map", "visibility")}
    chosen = select_scenes(version, table_root, small["scene"], split, scenes)
    ctx = _Context(root, table_root, version, small, chosen)
    ctx.read_sample_data()
    ctx.read_ego_poses()
    ctx.read_annotations()
    maps = {}
    if with_map:
        for loc in sorted({ctx.location_of(s) for s in chosen}):
            path = root / "maps" / "expansion" / f"{loc}.json"
            if path.is_file():
                maps[loc] = prepare_map(path, loc)
    options = f"map_margin={map_margin_m};with_map={with_map}"
    units = []
    for i, scene in enumerate(chosen):
        unit = ctx.build_unit(i, scene, maps, map_margin_m)
        units.append(_with_fingerprint(unit, options))
    return units


def _with_fingerprint(unit: SceneUnit, options: str) -> SceneUnit:
    object.__setattr__(unit, "fingerprint", _fingerprint(unit, options))
    return unit


class _Context:
    """The tables of one conversion run, sliced by scene as they stream in."""

    def __init__(self, root: Path, table_root: Path, version: str, small: dict[str, list[dict[str, Any]]],
                 chosen: list[dict[str, Any]]) -> None:
        self.root, self.table_root, self.version, self.small = root, table_root, version, small
        self.problems: dict[int, list[SceneProblem]] = defaultdict(list)
        self.all_samples = {s["token"]: s for s in small["sample"]}
        self.scene_samples: list[list[str]] = []
        self.sample_scene: dict[str, tuple[int, int]] = {}
        sample_file = str(table_root / "sample.json")
        for i, scene in enumerate(chosen):
            order: list[str] = []
            tok = scene["first_sample_token"]
            while tok:
                if tok not in self.all_samples:
                    self.problems[i].append(SceneProblem("dangling sample token", sample_file, tok, "next"))
                    break
                self.sample_scene[tok] = (i, len(order))
                order.append(tok)
                tok = self.all_samples[tok]["next"]
            self.scene_samples.append(order)
        self.channel = {}
        sensors = {s["token"]: s for s in small["sensor"]}
        self.calib = {c["token"]: c for c in small["calibrated_sensor"]}
        for c in small["calibrated_sensor"]:
            s = sensors.get(c["sensor_token"])
            if s is None:
                raise HipadInputError("dangling sensor token", file=str(table_root / "calibrated_sensor.json"),
                                      record=c["token"], field="sensor_token")
            self.channel[c["token"]] = (s["channel"], s["modality"])
        self.logs = {lg["token"]: lg for lg in small["log"]}
        self.sd: list[dict[str, list[Any]]] = [defaultdict(list) for _ in chosen]
        self.ego: dict[str, tuple[int, list[float], list[float]]] = {}
        self.ann: list[dict[str, Any]] = [defaultdict(list) | {"numbers": array("d")} for _ in chosen]

    def location_of(self, scene: dict[str, Any]) -> str:
        log = self.logs.get(scene["log_token"])
        if log is None:
            raise HipadInputError("dangling log token", file=str(self.table_root / "scene.json"),
                                  record=scene["token"], field="log_token")
        return str(log["location"])

    def _owner(self, record: dict[str, Any], file: str) -> tuple[int, int] | None:
        st = record["sample_token"]
        hit = self.sample_scene.get(st)
        if hit is None and st not in self.all_samples:
            raise HipadInputError("dangling sample token", file=file, record=record["token"], field="sample_token")
        return hit

    def read_sample_data(self) -> None:
        file = str(self.table_root / "sample_data.json")
        for chunk in iter_records(self.table_root, "sample_data"):
            for r in chunk:
                try:
                    hit = self._owner(r, file)
                    if hit is None:
                        continue
                    ch = self.channel.get(r["calibrated_sensor_token"])
                    if ch is None:
                        self.problems[hit[0]].append(SceneProblem("dangling calibrated_sensor token", file,
                                                                  r["token"], "calibrated_sensor_token"))
                        continue
                    if ch[0] != "LIDAR_TOP" and not (ch[1] == "camera" and r["is_key_frame"]):
                        continue
                    d = self.sd[hit[0]]
                    for k in ("token", "ego_pose_token", "calibrated_sensor_token", "timestamp", "is_key_frame",
                              "filename", "width", "height"):
                        d[k].append(r[k])
                    d["channel"].append(ch[0])
                    d["sample_index"].append(hit[1])
                except KeyError as e:
                    raise HipadInputError("missing field", file=file, record=str(r.get("token", "?")),
                                          field=str(e.args[0])) from None

    def read_ego_poses(self) -> None:
        needed = {t for d in self.sd for t in d["ego_pose_token"]}
        file = str(self.table_root / "ego_pose.json")
        for chunk in iter_records(self.table_root, "ego_pose"):
            for r in chunk:
                try:
                    if r["token"] in needed:
                        self.ego[r["token"]] = (r["timestamp"], r["translation"], r["rotation"])
                except KeyError as e:
                    raise HipadInputError("missing field", file=file, record=str(r.get("token", "?")),
                                          field=str(e.args[0])) from None

    def read_annotations(self) -> None:
        """Keep each scene's boxes as columns (strings in lists, numbers in flat float arrays), not as dicts."""
        file = str(self.table_root / "sample_annotation.json")
        for chunk in iter_records(self.table_root, "sample_annotation"):
            for r in chunk:
                try:
                    hit = self._owner(r, file)
                    if hit is None:
                        continue
                    c = self.ann[hit[0]]
                    c["token"].append(r["token"])
                    c["instance"].append(r["instance_token"])
                    c["attribute_tokens"].append(r["attribute_tokens"] or "")
                    c["visibility"].append(str(r["visibility_token"]))
                    c["prev"].append(r["prev"])
                    c["next"].append(r["next"])
                    c["sample_index"].append(hit[1])
                    c["num_lidar_pts"].append(r["num_lidar_pts"])
                    c["num_radar_pts"].append(r["num_radar_pts"])
                    c["numbers"].extend(r["translation"])
                    c["numbers"].extend(r["size"])
                    c["numbers"].extend(r["rotation"])
                except KeyError as e:
                    raise HipadInputError("missing field", file=file, record=str(r.get("token", "?")),
                                          field=str(e.args[0])) from None

    def build_unit(self, i: int, scene: dict[str, Any], maps: dict[str, Any], margin_m: float) -> SceneUnit:
        from hipad_data.converters.nuscenes.scene_arrays import assemble_unit

        return assemble_unit(self, i, scene, maps, margin_m, crop_map)

    def instance_index(self) -> dict[str, dict[str, Any]]:
        if not hasattr(self, "_instances"):
            self._instances = {r["token"]: r for r in self.small["instance"]}
        return self._instances

    def category_names(self) -> dict[str, str]:
        return {c["token"]: c["name"] for c in self.small["category"]}

    def attribute_names(self) -> dict[str, str]:
        return {a["token"]: a["name"] for a in self.small["attribute"]}

    def scene_split(self, name: str) -> str:
        return scene_split_name(self.version, name)
