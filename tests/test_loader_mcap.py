"""Images referenced inside MCAP logs (``<file>#<topic>@<ns>``): the loader reads them through one open reader
per log and gets the same pixels as from the JPEG files the log was written from."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from loader_fixtures import nuscenes_with_images

from hipad_data.converters.mcap import nuscenes2mcap
from hipad_data.export.mcap import export_mcap
from hipad_data.loader import ImageReader, LoaderConfig, build_sample

pytest.importorskip("mcap_protobuf")
pytest.importorskip("cv2")


def test_images_from_mcap_equal_images_from_files(tmp_path: Path) -> None:
    data, store = nuscenes_with_images(tmp_path / "src", n_scenes=1, samples=4, seed=6)
    (log,) = export_mcap(store.root, tmp_path / "logs", source_root=data)
    (unit,) = nuscenes2mcap.list_units([log])
    from_log = nuscenes2mcap.convert(unit)
    ref = str(from_log.cameras.image_path[1, 0])
    assert "#" in ref and "@" in ref
    reader = ImageReader()
    cfg = LoaderConfig(image_root=str(data), load_images=True)
    a = build_sample(from_log, 1, None, cfg, reader=reader)
    clip = store.read(store.clip_ids()[0])
    b = build_sample(clip, 1, None, cfg)
    names = [str(n) for n in clip.cameras.name]
    order = [names.index(str(n)) for n in from_log.cameras.name]  # the log lists cameras by topic name
    np.testing.assert_array_equal(a["images"], b["images"][order])
    np.testing.assert_allclose(a["image_from_ego"], b["image_from_ego"][order], rtol=1e-6, atol=1e-3)
    assert len(reader._logs) == 1  # one open reader for the log, reused for all six cameras
    reader.close()


@pytest.mark.parametrize(("flavour", "storage"), [("ros1", "bag"), ("ros2", "sqlite3"), ("ros2", "mcap"),
                                                  ("ros2", "bare-mcap")])
def test_images_from_ros_logs_equal_images_from_files(tmp_path: Path, flavour: str, storage: str) -> None:
    pytest.importorskip("rosbags")
    from hipad_data.converters.mcap import ros
    from hipad_data.converters.mcap.ros_profile import RosProfile
    from hipad_data.testing.ros_logs import write_ros_log

    data, store = nuscenes_with_images(tmp_path / "src", n_scenes=1, samples=3, seed=7)
    clip = store.read(store.clip_ids()[0])
    log = write_ros_log(clip, tmp_path / "log", flavour, storage, source_root=data)
    from_log = ros.convert(ros.list_units([log], RosProfile(name=flavour))[0])
    ref = str(from_log.cameras.image_path[1, 0])
    assert ref.startswith(str(log)) and "#" in ref
    reader = ImageReader()
    cfg = LoaderConfig(load_images=True)
    a = build_sample(from_log, 1, None, cfg, reader=reader)
    b = build_sample(clip, 1, None, LoaderConfig(image_root=str(data), load_images=True))
    names = [str(n) for n in clip.cameras.name]
    order = [names.index(str(n)) for n in from_log.cameras.name]
    np.testing.assert_array_equal(a["images"], b["images"][order])
    assert len(reader._logs) == 1
    with pytest.raises(KeyError):
        reader.read_bytes(ref.rpartition("@")[0] + "@1")  # no message at that time
    reader.close()
