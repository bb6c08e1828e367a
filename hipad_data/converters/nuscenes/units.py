"""Plan a nuScenes conversion: select scenes first, then read the large tables once and slice them per scene.

The large tables (sample_data, ego_pose, sample_annotation) are parsed by Arrow's C++ JSON reader and joined
with vectorised Arrow kernels; no Python object is created per record. The result is one small, picklable
:class:`SceneUnit` per scene holding just its rows, so workers never touch the whole dataset. Problems that concern
one scene (a dangling token inside it) travel with its unit and fail only that clip; problems with a whole file
fail the run before anything is written.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from hipad_data.converters.nuscenes.checks import quaternion_problems
from hipad_data.converters.nuscenes.map_layers import CroppedMap, crop_map, prepare_map
from hipad_data.converters.nuscenes.splits import scene_split_name, split_scenes
from hipad_data.converters.nuscenes.tables import TABLES, load_table, read_arrow_table, table_path
from hipad_data.errors import HipadInputError
from hipad_data.version import __version__

DEFAULT_MAP_MARGIN_M = 60.0
_LIDAR, _CAMERA, _OTHER = 0, 1, 2


@dataclass(frozen=True)
class SceneProblem:
    """A bad record found while planning units, kept with its scene and raised when that scene converts (so
    ``--keep-going`` skips only the scenes it affects)."""

    reason: str
    file: str
    record: str
    field: str

    def error(self) -> HipadInputError:
        """The input error this problem raises."""
        return HipadInputError(self.reason, file=self.file, record=self.record, field=self.field)


@dataclass(frozen=True, eq=False)
class SceneUnit:
    """One scene's share of the tables: its samples, sample_data (LIDAR_TOP chain and camera keyframes, with
    their ego poses joined in), annotations (with category and attribute names joined in), calibrations, and
    its cropped map. Arrow tables pickle compactly; the worker turns them into arrays."""

    clip_id: str
    version: str
    dataroot: str
    table_root: str
    scene_name: str
    location: str
    split: str
    attributes: dict[str, str]
    sample_token: tuple[str, ...]
    sample_us: tuple[int, ...]
    sample_data: pa.Table  # columns of SCHEMAS["sample_data"] + sample_index, channel, ego_translation, ...
    annotations: pa.Table  # columns of SCHEMAS["sample_annotation"] + sample_index, category, attribute, ...
    calibration: dict[str, dict[str, Any]]  # calibrated_sensor token -> record
    map: CroppedMap | None
    problems: tuple[SceneProblem, ...] = ()
    fingerprint: str = field(default="")

    @property
    def source(self) -> str:
        """What error messages name as the clip's input: the table folder (the scene is in the clip id)."""
        return self.table_root


def select_scenes(version: str, table_root: Path, scenes_table: list[dict[str, Any]], split: str | None,
                  names: list[str] | None) -> list[dict[str, Any]]:
    """The scene records chosen by ``split`` and ``names`` (both None: all), in table order; a duplicate scene
    name or an unknown requested name is an input error."""
    by_name: dict[str, dict[str, Any]] = {}
    for s in scenes_table:
        if s["name"] in by_name:  # two scenes would write the same clip: one would be lost silently
            raise HipadInputError(f"scene name {s['name']!r} is used twice", file=str(table_root / "scene.json"),
                                  record=s["token"], field="name")
        by_name[s["name"]] = s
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


def _first_null_token(table: pa.Table, mask: pa.Array) -> str:
    row = int(pc.index(mask, True).as_py())
    return str(table.column("token")[row].as_py())


def _check_samples(table: pa.Table, all_samples: pa.Array, file: str) -> None:
    dangling = pc.invert(pc.is_in(table.column("sample_token"), value_set=all_samples))
    if pc.any(dangling).as_py():
        raise HipadInputError("dangling sample token", file=file, record=_first_null_token(table, dangling),
                              field="sample_token")


def _lists(table: pa.Table, name: str, width: int, file: str) -> pa.Table:
    """Check that a list column has ``width`` numbers in every row (e.g. a translation has 3)."""
    col = table.column(name)
    bad = pc.not_equal(pc.list_value_length(col), width)
    if pc.any(bad).as_py():
        raise HipadInputError(f"expected {width} numbers", file=file, record=_first_null_token(table, bad),
                              field=name)
    return table


def list_units(dataroot: str | Path, version: str, *, split: str | None = None, scenes: list[str] | None = None,
               map_margin_m: float = DEFAULT_MAP_MARGIN_M, with_map: bool = True) -> list[SceneUnit]:
    """One picklable unit per selected scene of ``dataroot/version`` (the JSON tables, read once here).

    ``split`` (an official split name or one from ``<version>/splits.json``) and ``scenes`` (scene names) select
    scenes (all when both are None); ``map_margin_m``: map elements are cropped to the driven area plus this
    margin (metres); ``with_map`` reads ``maps/expansion/<location>.json``. Each unit carries its scene's share of
    the tables, so :func:`~hipad_data.converters.nuscenes.scene_clip.convert` reads no file but the CAN bus.
    """
    root = Path(dataroot)
    table_root = root / version
    if not table_root.is_dir():
        raise HipadInputError(f"no table folder for version {version}", file=str(table_root))
    for name in TABLES:
        table_path(table_root, name)
    small = {n: load_table(table_root, n) for n in ("category", "attribute", "sensor", "calibrated_sensor", "log",
                                                    "scene", "instance", "sample", "map", "visibility")}
    chosen = select_scenes(version, table_root, small["scene"], split, scenes)
    problems: dict[int, list[SceneProblem]] = {i: [] for i in range(len(chosen))}
    samples = {s["token"]: s for s in small["sample"]}
    logs = {lg["token"]: lg for lg in small["log"]}

    # Sample order per scene, by the scene's linked list (the devkit's order).
    scene_samples: list[list[str]] = []
    for i, scene in enumerate(chosen):
        order, tok = [], scene["first_sample_token"]
        while tok:
            if tok not in samples:
                problems[i].append(SceneProblem("dangling sample token", str(table_root / "sample.json"), tok,
                                                "next"))
                break
            order.append(tok)
            tok = samples[tok]["next"]
        scene_samples.append(order)
    sel_tokens = pa.array([t for order in scene_samples for t in order], pa.string())
    sel_scene = np.array([i for i, order in enumerate(scene_samples) for _ in order], np.int64)
    sel_order = np.array([k for order in scene_samples for k in range(len(order))], np.int64)
    all_samples = pa.array(list(samples), pa.string())

    sensors = {s["token"]: s for s in small["sensor"]}
    cs_tokens, cs_code, cs_channel = [], [], []
    for c in small["calibrated_sensor"]:
        s = sensors.get(c["sensor_token"])
        if s is None:
            raise HipadInputError("dangling sensor token", file=str(table_root / "calibrated_sensor.json"),
                                  record=c["token"], field="sensor_token")
        cs_tokens.append(c["token"])
        cs_channel.append(s["channel"])
        cs_code.append(_LIDAR if s["channel"] == "LIDAR_TOP" else _CAMERA if s["modality"] == "camera" else _OTHER)
    calib = {c["token"]: c for c in small["calibrated_sensor"]}

    sd = _sample_data(table_root, all_samples, sel_tokens, sel_scene, sel_order, cs_tokens, cs_code, cs_channel,
                      problems)
    sd = _join_ego_poses(table_root, sd, problems)
    ann = _annotations(table_root, all_samples, sel_tokens, sel_scene, sel_order, small, problems)

    maps = {}
    if with_map:
        for loc in sorted({_location(logs, s, table_root) for s in chosen}):
            path = root / "maps" / "expansion" / f"{loc}.json"
            if path.is_file():
                maps[loc] = prepare_map(path, loc)
    sd_groups, ann_groups = _group(sd, len(chosen)), _group(ann, len(chosen))
    options = f"map_margin={map_margin_m};with_map={with_map}"
    units = []
    for i, scene in enumerate(chosen):
        sdi = sd_groups[i]
        loc = _location(logs, scene, table_root)
        cropped = None
        if loc in maps:
            lidar = sdi.filter(pc.equal(sdi.column("channel"), "LIDAR_TOP"))
            lidar = lidar.take(pc.sort_indices(lidar, [("timestamp", "ascending")]))
            xy = _numbers(lidar.column("ego_translation"), 3)[:, :2]
            if len(xy):
                cropped = crop_map(maps[loc], xy, map_margin_m)
        log = logs[scene["log_token"]]
        used_cs = set(sdi.column("calibrated_sensor_token").to_pylist())
        unit = SceneUnit(
            clip_id=f"nuscenes-{scene['name']}", version=version, dataroot=str(root), table_root=str(table_root),
            scene_name=scene["name"], location=loc, split=scene_split_name(version, scene["name"]),
            attributes={"scene_token": scene["token"], "description": str(scene.get("description", "")),
                        "log_token": log["token"], "logfile": str(log.get("logfile", "")),
                        "vehicle": str(log.get("vehicle", "")), "date_captured": str(log.get("date_captured", ""))},
            sample_token=tuple(scene_samples[i]),
            sample_us=tuple(int(samples[t]["timestamp"]) for t in scene_samples[i]),
            sample_data=sdi, annotations=ann_groups[i],
            calibration={t: calib[t] for t in sorted(used_cs) if t in calib}, map=cropped,
            problems=tuple(problems[i]))
        object.__setattr__(unit, "fingerprint", _fingerprint(unit, options))
        units.append(unit)
    return units


def _location(logs: dict[str, dict[str, Any]], scene: dict[str, Any], table_root: Path) -> str:
    log = logs.get(scene["log_token"])
    if log is None:
        raise HipadInputError("dangling log token", file=str(table_root / "scene.json"), record=scene["token"],
                              field="log_token")
    return str(log["location"])


def _flag_rows(problems: dict[int, list[SceneProblem]], scene: np.ndarray, bad: np.ndarray,
               tokens: pa.Array | pa.ChunkedArray, reason: str, file: str, field: str) -> None:
    """The first bad row of each scene becomes that scene's problem (its clip fails, the others convert)."""
    for i in np.unique(scene[bad]):
        j = int(np.nonzero(bad & (scene == i))[0][0])
        problems[int(i)].append(SceneProblem(reason, file, str(tokens[j].as_py()), field))


def _check_poses(problems: dict[int, list[SceneProblem]], scene: np.ndarray, tokens: pa.Array, file: str,
                 translation: np.ndarray, rotation: np.ndarray) -> None:
    """Non-finite translations, non-finite or zero quaternions (normalising [0, 0, 0, 0] gives NaN)."""
    _flag_rows(problems, scene, ~np.isfinite(translation).all(axis=1), tokens, "non-finite value", file,
               "translation")
    non_finite, zero = quaternion_problems(rotation)
    _flag_rows(problems, scene, non_finite, tokens, "non-finite value", file, "rotation")
    _flag_rows(problems, scene, zero, tokens, "zero quaternion: not a rotation", file, "rotation")


def _numbers(col: pa.ChunkedArray | pa.Array, width: int) -> np.ndarray:
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    flat = arr.flatten().to_numpy(zero_copy_only=False)
    return np.asarray(flat, dtype=np.float64).reshape(-1, width)


def _sample_data(table_root: Path, all_samples: pa.Array, sel_tokens: pa.Array, sel_scene: np.ndarray,
                 sel_order: np.ndarray, cs_tokens: list[str], cs_code: list[int], cs_channel: list[str],
                 problems: dict[int, list[SceneProblem]]) -> pa.Table:
    file = str(table_root / "sample_data.json")
    sd = read_arrow_table(table_root, "sample_data")
    _check_samples(sd, all_samples, file)
    sel = pc.index_in(sd.column("sample_token"), value_set=sel_tokens)
    sd = sd.filter(pc.is_valid(sel))
    sel = pc.index_in(sd.column("sample_token"), value_set=sel_tokens).to_numpy(zero_copy_only=False)
    scene = sel_scene[sel.astype(np.int64)]
    cs = pc.index_in(sd.column("calibrated_sensor_token"), value_set=pa.array(cs_tokens, pa.string()))
    cs_np = cs.to_numpy(zero_copy_only=False)
    dangling = np.isnan(cs_np) if cs_np.dtype.kind == "f" else np.zeros(len(cs_np), bool)
    _flag_rows(problems, scene, dangling, sd.column("token"), "dangling calibrated_sensor token", file,
               "calibrated_sensor_token")
    cs_idx = np.where(dangling, 0, np.nan_to_num(cs_np)).astype(np.int64)
    code = np.where(dangling, _OTHER, np.asarray(cs_code, np.int64)[cs_idx] if cs_code else _OTHER)
    key = sd.column("is_key_frame").to_numpy(zero_copy_only=False)
    keep = (code == _LIDAR) | ((code == _CAMERA) & key)
    sd = sd.filter(pa.array(keep))
    channel = np.asarray(cs_channel, dtype=object)[cs_idx[keep]] if cs_channel else np.zeros(0, object)
    sd = sd.append_column("scene", pa.array(scene[keep])).append_column(
        "sample_index", pa.array(sel_order[sel.astype(np.int64)][keep])).append_column(
        "channel", pa.array(channel.tolist(), pa.string()))
    return sd


def _join_ego_poses(table_root: Path, sd: pa.Table, problems: dict[int, list[SceneProblem]]) -> pa.Table:
    file = str(table_root / "ego_pose.json")
    ego = read_arrow_table(table_root, "ego_pose")
    ego = ego.filter(pc.is_in(ego.column("token"), value_set=sd.column("ego_pose_token").combine_chunks()))
    _lists(ego, "translation", 3, file)
    _lists(ego, "rotation", 4, file)
    idx = pc.index_in(sd.column("ego_pose_token"), value_set=ego.column("token").combine_chunks())
    missing = pc.is_null(idx)
    if pc.any(missing).as_py():
        _flag_rows(problems, sd.column("scene").to_numpy(), missing.to_numpy(zero_copy_only=False),
                   sd.column("token"), "dangling ego_pose token", str(table_root / "sample_data.json"),
                   "ego_pose_token")
        idx = pc.fill_null(idx, 0)
    if ego.num_rows == 0:
        zeros = pa.array([[0.0] * 3] * sd.num_rows, pa.list_(pa.float64()))
        return sd.append_column("ego_translation", zeros).append_column(
            "ego_rotation", pa.array([[1.0, 0, 0, 0]] * sd.num_rows, pa.list_(pa.float64())))
    translation, rotation = ego.column("translation").take(idx), ego.column("rotation").take(idx)
    _check_poses(problems, sd.column("scene").to_numpy(), sd.column("ego_pose_token").combine_chunks(), file,
                 _numbers(translation, 3), _numbers(rotation, 4))
    return sd.append_column("ego_translation", translation).append_column("ego_rotation", rotation)


def _annotations(table_root: Path, all_samples: pa.Array, sel_tokens: pa.Array, sel_scene: np.ndarray,
                 sel_order: np.ndarray, small: dict[str, list[dict[str, Any]]],
                 problems: dict[int, list[SceneProblem]]) -> pa.Table:
    file = str(table_root / "sample_annotation.json")
    ann = read_arrow_table(table_root, "sample_annotation")
    _check_samples(ann, all_samples, file)
    ann = ann.filter(pc.is_in(ann.column("sample_token"), value_set=sel_tokens))
    for name, width in (("translation", 3), ("size", 3), ("rotation", 4)):
        _lists(ann, name, width, file)
    sel = pc.index_in(ann.column("sample_token"), value_set=sel_tokens).to_numpy(zero_copy_only=False)
    sel = sel.astype(np.int64)
    scene = sel_scene[sel]
    tokens = ann.column("token").combine_chunks()
    _check_poses(problems, scene, tokens, file, _numbers(ann.column("translation"), 3),
                 _numbers(ann.column("rotation"), 4))
    size = _numbers(ann.column("size"), 3)
    _flag_rows(problems, scene, ~(np.isfinite(size) & (size >= 0)).all(axis=1), tokens,
               "box sizes (width, length, height) must be finite and >= 0", file, "size")
    categories = {c["token"]: c["name"] for c in small["category"]}
    inst_tokens = pa.array([r["token"] for r in small["instance"]], pa.string())
    inst_cat = pa.array([categories.get(r["category_token"]) for r in small["instance"]], pa.string())
    category = inst_cat.take(pc.index_in(ann.column("instance_token"), value_set=inst_tokens))
    attr_tokens = pa.array([a["token"] for a in small["attribute"]], pa.string())
    attr_names = pa.array([a["name"] for a in small["attribute"]], pa.string())
    n_attr = pc.list_value_length(ann.column("attribute_tokens"))
    first = pc.list_element(pc.if_else(pc.equal(n_attr, 0), pa.scalar([""], pa.list_(pa.string())),
                                       ann.column("attribute_tokens")), 0)
    attribute = pc.if_else(pc.equal(first, ""), "", attr_names.take(pc.index_in(first, value_set=attr_tokens)))
    return ann.append_column("scene", pa.array(scene)).append_column(
        "sample_index", pa.array(sel_order[sel])).append_column("category", category).append_column(
        "attribute", attribute).append_column("n_attributes", n_attr)


def _group(table: pa.Table, n: int) -> list[pa.Table]:
    """Split rows by their ``scene`` column into n compact tables (rows keep their file order)."""
    table = table.combine_chunks()  # take() on a many-chunk table re-concatenates the chunks on every call
    scene = table.column("scene").to_numpy()
    order = np.argsort(scene, kind="stable")
    bounds = np.searchsorted(scene[order], np.arange(n + 1))
    return [table.take(pa.array(order[bounds[i]:bounds[i + 1]])).drop_columns(["scene"]) for i in range(n)]


def _fingerprint(unit: SceneUnit, options: str) -> str:
    """A hash of everything the clip is made from: its rows, calibration, map crop and the options."""
    h = hashlib.blake2b(digest_size=16)
    h.update(f"{__version__};{options};{unit.clip_id};{unit.split};{unit.location}".encode())
    h.update(repr((unit.sample_token, unit.sample_us, sorted(unit.attributes.items()))).encode())
    h.update(repr(sorted((k, repr(v)) for k, v in unit.calibration.items())).encode())
    for table in (unit.sample_data, unit.annotations):
        sink = pa.BufferOutputStream()
        with pa.ipc.new_stream(sink, table.schema) as w:
            w.write_table(table)
        h.update(sink.getvalue())
    if unit.map is not None:
        for arr in (unit.map.element_id, unit.map.kind, unit.map.is_polygon, unit.map.point_offsets,
                    unit.map.points_m):
            h.update(arr.tobytes())
    h.update(repr([(p.reason, p.record) for p in unit.problems]).encode())
    lidar = _lidar_presence(unit)
    if any(lidar):  # datasets without point clouds keep their fingerprints
        h.update(lidar)
    return h.hexdigest()


def _lidar_presence(unit: SceneUnit) -> bytes:
    """Which LIDAR_TOP keyframe files exist (the clip's ``lidar_path`` column depends on it): adding the point
    clouds to a dataset re-converts its clips."""
    sd = unit.sample_data
    if sd.num_rows == 0 or "filename" not in sd.column_names:
        return b""
    key = pc.and_(pc.equal(sd.column("channel"), "LIDAR_TOP"), sd.column("is_key_frame"))
    names = sd.filter(key).column("filename").to_pylist()
    return bytes(bool(n) and (Path(unit.dataroot) / n).is_file() for n in names)
