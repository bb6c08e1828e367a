"""Planning through a cache of each source: nuScenes (2 Hz keyframes: the obstacles by time are exactly the next
keyframes by index, as the references take them), Bench2Drive (10 Hz: every 5th frame) and MCAP (no point counts:
the same collisions as the nuScenes clip of the same scene)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hipad_data.cache import ClipStore
from hipad_data.clip import Clip
from hipad_data.geometry import invert_rigid, matrix_from_pose
from hipad_data.gt import clip_ground_truth, load_config
from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop
from hipad_data.metrics.planning.obstacles import FROM_KEYFRAME, PAST_END, future_obstacles

PROTOCOLS = ("sparsedrive", "stp3", "uniad", "bevplanner")


def _selection_is(clip: Clip, every: int) -> None:
    """Step j of keyframe k uses exactly the boxes of keyframe k + every (j + 1), or is past the end."""
    k = np.arange(clip.n_frames)
    ob = future_obstacles([clip], np.zeros(len(k), np.int64), k, 6)
    for s in k:
        for j in range(6):
            kk = s + every * (j + 1)
            got = ob.center_m[(ob.sample == s) & (ob.step == j)]
            if kk >= clip.n_frames:
                assert ob.step_source[s, j] == PAST_END and len(got) == 0
                continue
            assert ob.step_source[s, j] == FROM_KEYFRAME
            np.testing.assert_array_equal(got, clip.agents.center_m[clip.agents_at(int(kk))])


def test_nuscenes_selection_equals_the_index_selection(nuscenes_cache) -> None:  # type: ignore[no-untyped-def]
    for clip_id in nuscenes_cache.clip_ids():
        _selection_is(nuscenes_cache.read(clip_id), 1)


@pytest.fixture(scope="module")
def b2d_clip(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Clip]:
    from hipad_data.converters import bench2drive
    from hipad_data.converters.driver import run_conversion
    from hipad_data.testing.bench2drive import generate

    root = tmp_path_factory.mktemp("b2d")
    generate(root / "data", root / "maps", n_frames=40, n_clips=1, images=False)
    run_conversion(bench2drive.convert, bench2drive.list_units(root / "data", maps=root / "maps"), root / "cache",
                   executor="serial")
    store = ClipStore(root / "cache")
    return root / "cache", store.read(store.clip_ids()[0])


def test_bench2drive_steps_are_every_fifth_frame(b2d_clip) -> None:  # type: ignore[no-untyped-def]
    _, clip = b2d_clip
    assert np.all(np.diff(clip.keyframes.timestamp_ns) == 100_000_000)  # 10 Hz
    _selection_is(clip, 5)
    # The preset's GT: the LIDAR_TOP origin of frame k + 5 (j + 1) in the lidar frame of k (a loop over poses).
    gt = clip_ground_truth(clip, load_config(None, preset="sparsedrive"))
    kf = clip.keyframes
    world_lidar = [matrix_from_pose(kf.ego_translation_m[i], kf.ego_rotation_wxyz[i]) @ clip.ego_from_lidar
                   for i in range(clip.n_frames)]
    for k in range(clip.n_frames):
        inv = invert_rigid(world_lidar[k])
        for j in range(6):
            i = k + 5 * (j + 1)
            assert bool(gt.valid["temporal_2hz"][k, j]) == (i < clip.n_frames)
            if i < clip.n_frames:
                want = inv[:3, :3] @ world_lidar[i][:3, 3] + inv[:3, 3]
                np.testing.assert_allclose(gt.points_m["temporal_2hz"][k, j], want[:2], atol=1e-9)


def test_bench2drive_lights_and_signs_are_kept(b2d_clip, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Bench2Drive stores no point count for lights and signs (-1): sparsedrive keeps them, and the report counts
    them: one light and one sign per frame, at each step inside the clip of the scored samples."""
    cache, clip = b2d_clip
    gt = clip_ground_truth(clip, load_config(None))
    results = {str(t): {"plan": {"temporal_2hz": gt.points_m["temporal_2hz"][i].tolist()}}
               for i, t in enumerate(clip.keyframes.token)}
    pred = tmp_path / "pred.json"
    pred.write_text(json.dumps({"results": results}))
    report, _ = evaluate_open_loop(cache, pred, OpenLoopOptions(metrics=("planning",)))
    unknown = clip.agents.num_lidar_pts < 0
    assert set(clip.agents.category[unknown].tolist()) == {"traffic_light", "traffic_sign"}
    per_frame = np.bincount(clip.agents.frame_index[unknown], minlength=clip.n_frames)
    want = sum(int(per_frame[k + 5 * (j + 1)]) for k in range(clip.n_frames) for j in range(6)
               if k + 5 * (j + 1) < clip.n_frames)
    assert report["planning"]["obstacles"]["unknown_lidar_pts_kept"] == want == 2 * sum(
        min(6, (clip.n_frames - 1 - k) // 5) for k in range(clip.n_frames))


@pytest.fixture(scope="module")
def nuscenes_and_mcap(synth_nuscenes, nuscenes_cache, tmp_path_factory):  # type: ignore[no-untyped-def]
    """One synthetic scene through its nuScenes clip and through export-mcap + convert mcap."""
    pytest.importorskip("mcap_protobuf")
    from hipad_data.converters.driver import run_conversion
    from hipad_data.converters.mcap import nuscenes2mcap
    from hipad_data.export.mcap import write_clip_mcap

    data, _ = synth_nuscenes
    tmp = tmp_path_factory.mktemp("mcap")
    clip = nuscenes_cache.read(nuscenes_cache.clip_ids()[0])
    log = tmp / f"{clip.clip_id}.mcap"
    write_clip_mcap(clip, log, source_root=data, id_chars=4)
    run_conversion(nuscenes2mcap.convert, nuscenes2mcap.list_units([log]), tmp / "mcap-cache", executor="serial")
    mc = ClipStore(tmp / "mcap-cache")
    mcap_clip = mc.read(mc.clip_ids()[0])
    # The nuScenes clip with every count made known-positive: what "unknown, kept" must score like.
    a = clip.agents
    counted = type(a)(**{f: getattr(a, f) for f in a.__dataclass_fields__ if f != "num_lidar_pts"},
                      num_lidar_pts=np.where(a.num_lidar_pts == 0, 1, a.num_lidar_pts).astype(np.int32))
    kept = type(clip)(**{f: getattr(clip, f) for f in clip.__dataclass_fields__ if f != "agents"}, agents=counted)
    store = ClipStore(tmp / "all-kept", create=True)
    store.commit([store.write_clip(kept, kept.clip_id)])
    single = ClipStore(tmp / "nuscenes-one", create=True)
    single.commit([single.write_clip(clip, clip.clip_id)])
    return tmp, clip, mcap_clip


def _score(tmp: Path, cache: Path, clip: Clip, plans: np.ndarray, protocol: str) -> tuple[dict[str, Any], Any]:
    path = tmp / f"pred-{cache.name}-{protocol}.json"
    path.write_text(json.dumps({"results": {str(t): {"plan": {"temporal_2hz": plans[i].tolist()}}
                                            for i, t in enumerate(clip.keyframes.token)}}))
    return evaluate_open_loop(cache, path, OpenLoopOptions(metrics=("planning",), protocol=protocol))


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_nuscenes_and_mcap_clips_of_a_scene_score_alike(nuscenes_and_mcap, protocol: str) -> None:  # type: ignore[no-untyped-def]
    """The same plans (the GT moved 3 m right, by keyframe: onto the shoulder where the parked cars stand, so that
    every protocol has collisions to compare; traffic keeps clear of the GT path itself) score the same collisions
    through both clips; the MCAP clip has no point counts (-1), so sparsedrive keeps every box there and must match
    the nuScenes clip with every box kept (before: it dropped them all and reported 0 collisions)."""
    tmp, clip, mcap_clip = nuscenes_and_mcap
    np.testing.assert_array_equal(mcap_clip.keyframes.timestamp_ns, clip.keyframes.timestamp_ns)
    assert (mcap_clip.agents.num_lidar_pts == -1).all() and len(mcap_clip.agents) == len(clip.agents)
    gt = clip_ground_truth(clip, load_config(None))
    plans = gt.points_m["temporal_2hz"] + np.array([0.0, -3.0])
    reference = tmp / ("all-kept" if protocol == "sparsedrive" else "nuscenes-one")
    want, want_rows = _score(tmp, reference, clip, plans, protocol)
    got, got_rows = _score(tmp, tmp / "mcap-cache", mcap_clip, plans, protocol)
    collided = sum(int(np.sum(want_rows["planning_per_sample"][f"collision_{j}"])) for j in range(1, 7))
    assert collided > 0, "the comparison needs predicted collisions on the reference clip"
    for name in ("collision", "gt_collision"):
        for j in range(1, 7):
            np.testing.assert_array_equal(got_rows["planning_per_sample"][f"{name}_{j}"],
                                          want_rows["planning_per_sample"][f"{name}_{j}"], err_msg=f"{name}_{j}")
        assert got["planning"][name] == pytest.approx(want["planning"][name], abs=1e-12)
    if protocol == "sparsedrive":
        assert got["planning"]["obstacles"]["unknown_lidar_pts_kept"] == got["planning"]["obstacles"]["boxes"]
