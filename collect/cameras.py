"""Frame sources behind one small context-manager interface.

Every source yields :class:`Frame` objects with a capture time in integer
nanoseconds (wall clock, ``time.time_ns`` epoch): for live devices the host
time when the frame was grabbed (or the device's own clock for RealSense),
for files ``start_ns + index / fps``. ``read()`` returns ``None`` when the
source has ended or stopped delivering; ``end_reason`` then says why
(``"end of file"``, ``"camera stopped delivering"``, ...). Images are BGR
``uint8`` arrays (H, W, 3).

Sources: :class:`DeviceSource` (OpenCV device index), :class:`VideoFileSource`,
:class:`ImageFolderSource`, :class:`RealSenseSource` (``pip install
cobot-handling[realsense]``). :func:`open_source` picks one from a string.
"""

from __future__ import annotations

import re
import time
from typing import TYPE_CHECKING, Any
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import numpy as np

if TYPE_CHECKING:
    import cv2

from cchp.core.errors import DataError

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
_VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v")


@dataclass(frozen=True, eq=False)
class Frame:
    """One image: ``image`` (H, W, 3) BGR uint8, ``t_ns`` capture time (ns), ``index`` in the stream."""

    image: np.ndarray
    t_ns: int
    index: int


class FrameSource(ABC):
    """Base class: ``with source: frame = source.read()``; subclasses implement ``_open``/``_read``/``_close``.

    ``live`` is True for cameras (capture times are wall-clock times, so a receive delay means "late").
    """

    live: bool = False

    def __init__(self, name: str, fps: float) -> None:
        if not fps > 0:
            raise DataError(f"source {name}: fps must be positive")
        self.name = name
        self.fps = float(fps)
        self.serial = ""
        self.end_reason = ""
        self.size: tuple[int, int] | None = None  # (width, height), known after the first frame
        self._index = 0
        self._opened = False

    def __enter__(self) -> "FrameSource":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self) -> None:
        if not self._opened:
            self._open()
            self._opened = True

    def close(self) -> None:
        if self._opened:
            self._opened = False
            self._close()

    def frame_name(self, index: int) -> str:
        """A name for people of frame ``index`` (a file name for image folders)."""
        return f"{self.name} frame {index}"

    def read(self) -> Frame | None:
        """The next frame, or None when the source ended (see ``end_reason``)."""
        if not self._opened:
            raise DataError(f"source {self.name} is not open (use it in a with block)")
        if self.end_reason:
            return None
        got = self._read()
        if got is None:
            return None
        image, t_ns = got
        image = _as_bgr(image, self.name)
        size = (image.shape[1], image.shape[0])
        if self.size is None:
            self.size = size
        elif size != self.size:
            self.end_reason = f"frame size changed from {self.size} to {size}"
            return None
        frame = Frame(image, int(t_ns), self._index)
        self._index += 1
        return frame

    @abstractmethod
    def _open(self) -> None:
        """Acquire the device or file; raise DataError with the fix when impossible."""

    @abstractmethod
    def _read(self) -> tuple[np.ndarray, int] | None:
        """(image, capture time ns), or None after setting ``end_reason``."""

    def _close(self) -> None:
        """Release the device or file (default: nothing to release)."""


def _as_bgr(image: np.ndarray, name: str) -> np.ndarray:
    import cv2

    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.ndim == 3 and image.shape[2] == 3:
        return image
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    raise DataError(f"source {name}: unsupported image shape {image.shape}")


class VideoFileSource(FrameSource):
    """A video file; capture times are ``start_ns + index / fps`` (fps from the file unless given;
    ``start_ns`` defaults to the wall-clock time at opening).

    ``realtime``: deliver frames no faster than ``fps`` (replaying a file as if it were a camera).
    """

    def __init__(self, path: str | Path, name: str = "", fps: float | None = None, start_ns: int | None = None,
                 realtime: bool = False) -> None:
        self.path = Path(path)
        super().__init__(name or self.path.stem, fps or 30.0)
        self._fps_given = fps is not None
        self._start_given = start_ns
        self.start_ns = 0 if start_ns is None else int(start_ns)
        self.realtime = bool(realtime)
        self._cap: cv2.VideoCapture | None = None
        self._t_open = 0.0

    def _open(self) -> None:
        import cv2

        if not self.path.is_file():
            raise DataError(f"video file not found: {self.path}")
        cap = cv2.VideoCapture(str(self.path))
        ok, first = cap.read() if cap.isOpened() else (False, None)
        if not ok:
            cap.release()
            raise DataError(f"cannot read video {self.path} (not a video, or a codec OpenCV lacks)")
        if not self._fps_given:
            fps = cap.get(cv2.CAP_PROP_FPS)
            self.fps = float(fps) if fps and 1 <= fps <= 1000 else 30.0
        self._cap, self._first = cap, first
        self._t_open = time.monotonic()
        self.start_ns = time.time_ns() if self._start_given is None else int(self._start_given)

    def _read(self):
        if self.realtime:
            wait = self._t_open + self._index / self.fps - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        if self._first is not None:
            img, self._first = self._first, None
        else:
            assert self._cap is not None  # opened on entering
            ok, img = self._cap.read()
            if not ok:
                self.end_reason = "end of file"
                return None
        return img, self.start_ns + int(round(self._index * 1e9 / self.fps))

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def frame_name(self, index: int) -> str:
        return f"{self.path.name} frame {index}"


def _number_key(p: Path) -> tuple:
    return tuple(int(x) if x.isdigit() else x for x in re.split(r"(\d+)", p.name))


class ImageFolderSource(FrameSource):
    """Images in a folder in natural name order (``frame2.png`` before ``frame10.png``), played at ``fps``."""

    def __init__(self, path: str | Path, name: str = "", fps: float = 30.0, start_ns: int | None = None) -> None:
        self.path = Path(path)
        super().__init__(name or self.path.name, fps)
        self._start_given = start_ns
        self.start_ns = 0 if start_ns is None else int(start_ns)
        self._files: list[Path] = []

    def _open(self) -> None:
        if not self.path.is_dir():
            raise DataError(f"image folder not found: {self.path}")
        self._files = sorted((p for p in self.path.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES), key=_number_key)
        if not self._files:
            raise DataError(f"no images ({', '.join(_IMAGE_SUFFIXES)}) in {self.path}")
        self.start_ns = time.time_ns() if self._start_given is None else int(self._start_given)

    def _read(self):
        import cv2

        if self._index >= len(self._files):
            self.end_reason = "end of folder"
            return None
        p = self._files[self._index]
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            self.end_reason = f"unreadable image {p.name}"
            return None
        return img, self.start_ns + int(round(self._index * 1e9 / self.fps))

    def frame_name(self, index: int) -> str:
        return self._files[index].name if 0 <= index < len(self._files) else super().frame_name(index)


class DeviceSource(FrameSource):
    """An OpenCV capture device (``/dev/video<index>``, a webcam); capture time = host time at grab."""

    live = True

    def __init__(self, index: int, name: str = "", width: int = 640, height: int = 480, fps: float = 30.0,
                 timeout_s: float = 2.0) -> None:
        super().__init__(name or f"cam{index}", fps)
        self.index, self.width, self.height, self.timeout_s = int(index), int(width), int(height), float(timeout_s)
        self._cap: cv2.VideoCapture | None = None

    def _open(self) -> None:
        import cv2

        cap = cv2.VideoCapture(self.index)
        if not cap.isOpened():
            raise DataError(f"cannot open camera device {self.index} (is it connected and free?)")
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        cap.set(cv2.CAP_PROP_FPS, self.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        self._cap = cap

    def _read(self):
        assert self._cap is not None  # opened on entering
        t0 = time.monotonic()
        while time.monotonic() - t0 < self.timeout_s:
            if self._cap.grab():
                t_ns = time.time_ns()
                ok, img = self._cap.retrieve()
                if ok:
                    return img, t_ns
            time.sleep(0.005)
        self.end_reason = f"camera stopped delivering (no frame for {self.timeout_s:.1f} s)"
        return None

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class RealSenseSource(FrameSource):
    """Colour stream of an Intel RealSense camera (optional ``realsense`` extra: pyrealsense2).

    Capture time: the device's frame timestamp (ms, global time domain) converted to ns.
    """

    live = True

    def __init__(self, serial: str = "", name: str = "", width: int = 640, height: int = 480, fps: float = 30.0,
                 timeout_s: float = 2.0) -> None:
        super().__init__(name or f"rs{serial}", fps)
        self.serial, self.width, self.height, self.timeout_s = serial, int(width), int(height), float(timeout_s)
        self._pipe: Any = None  # a pyrealsense2.pipeline once started (no type information)

    def _open(self) -> None:
        try:
            import pyrealsense2 as rs
        except ImportError as e:
            raise DataError("RealSense sources need pyrealsense2: pip install 'cobot-handling[realsense]'") from e
        cfg = rs.config()
        if self.serial:
            cfg.enable_device(self.serial)
        cfg.enable_stream(rs.stream.color, self.width, self.height, rs.format.bgr8, int(self.fps))
        pipe = rs.pipeline()
        try:
            profile = pipe.start(cfg)
        except RuntimeError as e:
            raise DataError(f"cannot start RealSense {self.serial or '(first found)'}: {e}") from e
        self.serial = profile.get_device().get_info(rs.camera_info.serial_number)
        self._pipe = pipe

    def _read(self):
        try:
            frames = self._pipe.wait_for_frames(int(self.timeout_s * 1000))
        except RuntimeError:
            self.end_reason = f"camera stopped delivering (no frame for {self.timeout_s:.1f} s)"
            return None
        color = frames.get_color_frame()
        return np.asanyarray(color.get_data()).copy(), int(color.get_timestamp() * 1e6)

    def _close(self) -> None:
        if self._pipe is not None:
            self._pipe.stop()
            self._pipe = None


def open_source(spec: str, name: str, fps: float | None = None, start_ns: int | None = None,
                realtime: bool = False) -> FrameSource:
    """A source from a command-line string: ``0`` (device index), ``realsense[:SERIAL]``, a video file or an
    image folder (``realtime`` paces files at their fps). Raises DataError for anything else."""
    s = str(spec)
    if s.isdigit():
        return DeviceSource(int(s), name, fps=fps or 30.0)
    if s == "realsense" or s.startswith("realsense:"):
        return RealSenseSource(s.partition(":")[2], name, fps=fps or 30.0)
    p = Path(s)
    if p.is_dir():
        return ImageFolderSource(p, name, fps=fps or 30.0, start_ns=start_ns)
    if p.is_file():
        return VideoFileSource(p, name, fps=fps, start_ns=start_ns, realtime=realtime)
    raise DataError(f"camera source {s!r} is not a device index, 'realsense[:SERIAL]', a video file or an "
                    f"image folder")
