"""``convert mcap --extract-images``: the converter stays pure, the driver writes the JPEGs after the clip
converted, and a clip that fails leaves no image (nor temp file) behind; a resumed run still works."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hipad_data.cache.store import ClipStore
from hipad_data.cli.data_app import app
from hipad_data.clip import Clip
from hipad_data.converters import nuscenes
from hipad_data.converters.driver import run_conversion
from hipad_data.converters.mcap import nuscenes2mcap
from hipad_data.converters.side_files import Converted
from hipad_data.errors import ConversionError, HipadInputError
from hipad_data.export.mcap import write_clip_mcap
from hipad_data.testing.nuscenes.generator import SynthConfig, generate

pytest.importorskip("mcap_protobuf")
runner = CliRunner()


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Clip]:
    root = tmp_path_factory.mktemp("extract")
    generate(root / "data", SynthConfig(n_scenes=1, samples_per_scene=6, seed=5, with_images=True))
    run_conversion(nuscenes.convert, nuscenes.list_units(root / "data", "v1.0-mini"), root / "cache", executor="serial")
    store = ClipStore(root / "cache")
    return root / "data", store.read(store.clip_ids()[0])


def _log(source: tuple[Path, Clip], path: Path) -> Path:
    data, orig = source
    write_clip_mcap(orig, path, source_root=data)
    return path


def _corrupt_last_image(good: Path, bad: Path) -> None:
    """``bad``: ``good`` with the payload of its last image message (in file order) replaced by bytes that are
    not a protobuf message. The conversion only locates image messages, so it succeeds; extraction decodes them
    and fails on the last one, after it wrote the JPEGs of all the others."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(good, "rb") as f:
        msgs = list(make_reader(f).iter_messages(log_time_order=False))
    last = max(i for i, (_, ch, _) in enumerate(msgs) if ch.topic.endswith("/image_rect_compressed"))
    with open(bad, "wb") as f:
        w = Writer(f)
        w.start()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for i, (schema, ch, m) in enumerate(msgs):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if ch.id not in channels:
                channels[ch.id] = w.register_channel(ch.topic, ch.message_encoding, schemas[schema.id], ch.metadata)
            w.add_message(channels[ch.id], m.log_time, b"\xff\xff\xff\xff" if i == last else m.data, m.publish_time)
        w.finish()


def _jpegs(folder: Path) -> list[Path]:
    return sorted(folder.rglob("*.jpg")) if folder.exists() else []


def _temps(*folders: Path) -> list[Path]:
    return [p for d in folders if d.exists() for p in d.rglob("*") if ".tmp-" in p.name]


def test_convert_is_pure_and_the_driver_writes_the_images(source, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    data, orig = source
    log = _log(source, tmp_path / "scene.mcap")
    img = tmp_path / "img"
    (u,) = nuscenes2mcap.list_units([log], extract_images=img)
    res = nuscenes2mcap.convert(u)
    assert isinstance(res, Converted) and not img.exists()  # convert() wrote nothing
    # the same log without extraction: images referenced in the log
    plain = nuscenes2mcap.convert(nuscenes2mcap.list_units([log])[0])
    assert isinstance(plain, Clip)
    report = run_conversion(nuscenes2mcap.convert, [u], tmp_path / "cache", executor="serial")
    assert report.converted == [u.clip_id]
    clip = ClipStore(tmp_path / "cache").read(u.clip_id)
    # Identical to the clip without extraction except the image paths, and each path is the documented
    # DIR/<clip_id>/<camera>/<log time>.jpg of the message the log reference names.
    for part in ("keyframes", "ego", "agents"):
        for f in dataclasses.fields(getattr(clip, part)):
            np.testing.assert_array_equal(getattr(getattr(clip, part), f.name), getattr(getattr(plain, part), f.name))
    rig, ref = clip.cameras, plain.cameras
    np.testing.assert_array_equal(rig.image_valid, ref.image_valid)
    np.testing.assert_array_equal(rig.image_timestamp_ns, ref.image_timestamp_ns)
    expected = set()
    order = np.argsort(orig.cameras.name)  # the log's cameras come back sorted by name
    for (i, c), valid in np.ndenumerate(rig.image_valid):
        if not valid:
            continue
        ns = int(str(ref.image_path[i, c]).rpartition("@")[2])
        want = img / u.clip_id / str(rig.name[c]) / f"{ns}.jpg"
        assert Path(str(rig.image_path[i, c])) == want
        # the JPEG as recorded: the nuScenes source file the log was written from
        assert want.read_bytes() == (data / str(orig.cameras.image_path[i, order[c]])).read_bytes()
        expected.add(want)
    assert len(expected) == orig.n_frames * orig.cameras.n_cameras
    assert set(_jpegs(img)) == expected and not _temps(img, tmp_path / "cache")


def test_a_clip_whose_images_fail_leaves_no_image_and_a_rerun_resumes(source, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    good = _log(source, tmp_path / "good.mcap")
    log = tmp_path / "scene.mcap"
    _corrupt_last_image(good, log)
    img, cache = tmp_path / "img", tmp_path / "cache"
    args = ["convert", "mcap", "--input", str(log), "--out", str(cache), "--extract-images", str(img),
            "--executor", "serial"]
    r = runner.invoke(app, args)
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and str(log) in lines[0] and "unreadable image message" in lines[0], r.output
    assert _jpegs(img) == [] and not _temps(img, cache)  # the JPEGs written before the bad message are gone
    assert not (img / "mcap-scene").exists()  # and the clip's folder with them
    assert not list(cache.rglob("*.arrow"))
    log.write_bytes(good.read_bytes())  # the log repaired: the same command resumes and converts it
    r = runner.invoke(app, args)
    assert r.exit_code == 0 and "1 converted" in r.output, r.output
    clip = ClipStore(cache).read(ClipStore(cache).clip_ids()[0])
    assert len(_jpegs(img)) == int(clip.cameras.image_valid.sum())
    assert all(Path(str(p)).is_file() for p in clip.cameras.image_path[clip.cameras.image_valid])


def test_a_clip_file_that_cannot_be_written_takes_its_new_images_with_it(  # type: ignore[no-untyped-def]
        source, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    log = _log(source, tmp_path / "scene.mcap")
    img, cache = tmp_path / "img", tmp_path / "cache"
    units = nuscenes2mcap.list_units([log], extract_images=img)
    real = ClipStore.write_clip

    def failing(self: ClipStore, clip: Clip, fingerprint: str = "") -> object:
        assert _jpegs(img), "the images are written before the clip file"  # else this test would prove nothing
        raise HipadInputError("cannot write the output (No space left on device)", file=str(cache))

    monkeypatch.setattr(ClipStore, "write_clip", failing)
    with pytest.raises(ConversionError, match="No space left"):
        run_conversion(nuscenes2mcap.convert, units, cache, executor="serial")
    assert _jpegs(img) == [] and not _temps(img, cache)
    monkeypatch.setattr(ClipStore, "write_clip", real)
    assert run_conversion(nuscenes2mcap.convert, units, cache, executor="serial").converted == [units[0].clip_id]
    before = {p: p.read_bytes() for p in _jpegs(img)}
    assert before
    # --overwrite that fails: the images of the clip already in the cache existed before, so they stay.
    monkeypatch.setattr(ClipStore, "write_clip", failing)
    with pytest.raises(ConversionError):
        run_conversion(nuscenes2mcap.convert, units, cache, executor="serial", overwrite=True)
    assert {p: p.read_bytes() for p in _jpegs(img)} == before
    clip = ClipStore(cache).read(units[0].clip_id)
    assert all(Path(str(p)).is_file() for p in clip.cameras.image_path[clip.cameras.image_valid])
