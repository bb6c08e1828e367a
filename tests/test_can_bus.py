"""nuScenes CAN-bus columns against the generator's analytic motion: sign and magnitude of the acceleration and
the yaw rate on an accelerating and a turning scene (the converter interpolates the 50 Hz messages by time)."""

from __future__ import annotations

import numpy as np
import pytest

from hipad_data.cache import ClipStore
from hipad_data.converters import nuscenes
from hipad_data.converters.driver import run_conversion
from hipad_data.testing.nuscenes.generator import SynthConfig, generate
from hipad_data.testing.nuscenes.scenes import SceneSpec


@pytest.fixture(scope="module")
def can(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, SceneSpec], dict[str, dict[str, np.ndarray]]]:
    root = tmp_path_factory.mktemp("can")
    specs = generate(root / "data", SynthConfig(n_scenes=5, samples_per_scene=40, seed=2, tracks_per_scene=4))
    run_conversion(nuscenes.convert, nuscenes.list_units(root / "data", "v1.0-mini"), root / "cache", executor="serial")
    store = ClipStore(root / "cache")
    clips = {store.read(c).provenance.scene_name: store.read(c) for c in store.clip_ids()}
    by_kind = {s.kind: s for s in specs}
    return by_kind, {s.kind: clips[s.name].keyframes.extra for s in specs}


def _away_from(t: np.ndarray, edges: list[float], margin_s: float = 0.05) -> np.ndarray:
    """Keyframes farther than the margin from every edge (the 50 Hz messages on both sides agree there)."""
    return np.min(np.abs(t[:, None] - np.asarray(edges)[None]), axis=1) > margin_s


def test_can_acceleration_while_accelerating(can) -> None:  # type: ignore[no-untyped-def]
    """Hand-worked: the 'accelerate' scene goes from 1 to 13 m/s in 8 s on a straight road: +1.5 m/s^2 forward
    until 8 s, 0 after; no lateral acceleration; gravity (9.81) on z, as the CAN bus reports it."""
    specs, extra = can
    spec = specs["accelerate"]
    acc = extra["accelerate"]["can_accel_mps2"]
    t = spec.t_s(spec.sample_us)
    ok = _away_from(t, [8.0])
    assert ok.sum() >= 38 and (t < 8).sum() >= 15 and (t > 8).sum() >= 15
    want_x = np.where(t < 8.0, 1.5, 0.0)
    np.testing.assert_allclose(acc[ok, 0], want_x[ok], atol=1e-9)
    np.testing.assert_allclose(acc[:, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(acc[:, 2], 9.81, atol=1e-9)
    np.testing.assert_allclose(extra["accelerate"]["can_speed_mps"], spec.motion.speed(t), atol=1e-9)


def test_can_lateral_acceleration_and_yaw_rate_in_a_right_turn(can) -> None:  # type: ignore[no-untyped-def]
    """Hand-worked: the right turn runs at 6 m/s on a 15 m radius: lateral acceleration v^2 / r = 2.4 m/s^2 to the
    right (ego y is left: -2.4), yaw rate -6 / 15 = -0.4 rad/s, while on the arc; 0 on the straights."""
    specs, extra = can
    spec = specs["right_turn"]
    m = spec.motion
    t = spec.t_s(spec.sample_us)
    lead, arc = m.pieces[0].length_m, m.pieces[1].length_m
    t_in, t_out = lead / 6.0, (lead + arc) / 6.0  # constant speed 6 m/s
    ok = _away_from(t, [t_in, t_out])
    on_arc = (t > t_in) & (t < t_out)
    assert (ok & on_arc).sum() >= 6 and (ok & ~on_arc).sum() >= 10  # the arc lasts 23.6 m / 6 m/s = 3.9 s
    e = extra["right_turn"]
    np.testing.assert_allclose(e["can_accel_mps2"][ok, 1], np.where(on_arc, -2.4, 0.0)[ok], atol=1e-9)
    np.testing.assert_allclose(e["can_accel_mps2"][:, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(e["can_yaw_rate_radps"][ok], np.where(on_arc, -0.4, 0.0)[ok], atol=1e-9)


def test_scene_without_can_bus_is_nan_never_zero(can) -> None:  # type: ignore[no-untyped-def]
    specs, extra = can
    assert not specs["left_turn"].has_can_bus  # every fifth scene from the second has no CAN data
    assert np.isnan(extra["left_turn"]["can_accel_mps2"]).all()

