"""Frame sources: video files, image folders, the source factory and clear errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from cchp.core.errors import DataError
from collect.cameras import ImageFolderSource, RealSenseSource, VideoFileSource, open_source


def _write_video(path, n=10, size=(160, 120), fps=25.0):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert w.isOpened()
    for i in range(n):
        img = np.full((size[1], size[0], 3), 20 * i % 255, np.uint8)
        w.write(img)
    w.release()


def test_video_file_frames_and_timestamps(tmp_path):
    _write_video(tmp_path / "a.avi", n=10, fps=25.0)
    with VideoFileSource(tmp_path / "a.avi", "cam0", start_ns=1_000) as src:
        frames = []
        while (f := src.read()) is not None:
            frames.append(f)
    assert len(frames) == 10 and src.end_reason == "end of file"
    assert frames[0].image.shape == (120, 160, 3) and frames[0].image.dtype == np.uint8
    np.testing.assert_array_equal([f.t_ns for f in frames], 1_000 + np.round(np.arange(10) * 1e9 / 25).astype(int))
    assert src.fps == pytest.approx(25.0) and src.size == (160, 120)


def test_image_folder_natural_order(tmp_path):
    for i in (1, 2, 10):
        cv2.imwrite(str(tmp_path / f"f{i}.png"), np.full((8, 8), i, np.uint8))
    with ImageFolderSource(tmp_path, "cam1", fps=10.0, start_ns=0) as src:
        vals = []
        while (f := src.read()) is not None:
            vals.append((int(f.image[0, 0, 0]), f.t_ns))
    assert vals == [(1, 0), (2, 100_000_000), (10, 200_000_000)]


def test_unreadable_video_is_a_clear_error(tmp_path):
    (tmp_path / "bad.mp4").write_bytes(b"this is not a video")
    with pytest.raises(DataError, match="cannot read video"):
        with VideoFileSource(tmp_path / "bad.mp4"):
            pass
    with pytest.raises(DataError, match="not found"):
        VideoFileSource(tmp_path / "missing.mp4").open()


def test_empty_folder_and_bad_spec(tmp_path):
    with pytest.raises(DataError, match="no images"):
        ImageFolderSource(tmp_path).open()
    with pytest.raises(DataError, match="not a device index"):
        open_source(str(tmp_path / "nope"), "cam0")


def test_factory_picks_source_kind(tmp_path):
    _write_video(tmp_path / "v.avi", n=2)
    assert isinstance(open_source(str(tmp_path / "v.avi"), "cam0"), VideoFileSource)
    assert isinstance(open_source(str(tmp_path), "cam0"), ImageFolderSource)
    assert isinstance(open_source("realsense:123", "cam0"), RealSenseSource)


def test_frame_size_change_ends_the_stream(tmp_path):
    cv2.imwrite(str(tmp_path / "0.png"), np.zeros((8, 8), np.uint8))
    cv2.imwrite(str(tmp_path / "1.png"), np.zeros((9, 8), np.uint8))
    with ImageFolderSource(tmp_path) as src:
        assert src.read() is not None
        assert src.read() is None
    assert "size changed" in src.end_reason


def test_read_requires_open(tmp_path):
    _write_video(tmp_path / "v.avi", n=2)
    with pytest.raises(DataError, match="not open"):
        VideoFileSource(tmp_path / "v.avi").read()


def test_unavailable_hardware_is_a_clear_error():
    from collect.cameras import DeviceSource

    with pytest.raises(DataError, match="cannot open camera device 97"):
        DeviceSource(97).open()
    try:
        import pyrealsense2  # noqa: F401
    except ImportError:
        with pytest.raises(DataError, match="realsense"):
            RealSenseSource("123").open()
