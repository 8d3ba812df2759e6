"""MediaPipe backend: Google's MediaPipe Tasks ``HandLandmarker`` on the camera frames themselves.

The toolkit's built-in hand detector (``--detector mediapipe[:lite|full]``; docs/detectors.md). It runs
``mediapipe==0.10.31`` (the ``mediapipe`` extra, which ``make venv`` installs) with the hand models that
:mod:`collect.detectors.mediapipe_setup` builds from a pinned, hash-checked wheel; both are checked when a
detector is made, and a missing one is named with its install line.

What it reports, per camera frame:

- the 21 landmarks in OpenPose order (as :mod:`collect.hand_topology`) in the original image's pixels, in
  OpenCV's convention (pixel centres at integer coordinates: ``u = x * width - 0.5`` for MediaPipe's
  normalised ``x``), so they triangulate with the recording's calibration;
- of the commanding hand only (``hand``: 'right' or 'left', default the protocol's right hand). The
  handedness MediaPipe gives is for an ordinary, unmirrored camera (measured on real photos:
  tests/collect/test_mediapipe_photos.py); ``mirrored=True`` swaps it for a selfie view. By default
  (``num_hands=1``) the commanding hand is tracked, and a frame in which the tracked hand is the other one
  is searched for both hands (an IMAGE-mode landmarker of that camera). With ``num_hands=2`` and two hands
  of that side in view (two people), the one nearest the hand this camera reported last is kept, so the
  choice is stable from frame to frame; otherwise the one with the higher handedness score;
- ``conf``: MediaPipe has no per-keypoint confidence (its visibility and presence are 0 for hands), so all
  21 points carry the hand's handedness score (how sure the model is that this is a right / left hand, about
  0.5-1.0); a hand MediaPipe drops (below ``min_confidence``) gives no keypoints;
- no hand of that side: every keypoint missing (a gap, as OpenPose gives).

Each camera has its own ``HandLandmarker`` in VIDEO mode (its tracking state is per stream: the palm
detector runs only when the landmark model lost the hand), fed the frame's capture time. ``mode='image'``
runs palm detection on every frame (stills, or frames far apart). An image that is missing or empty raises
:class:`DetectorError` (the recorder counts it as a ``detector_error`` health event).
"""

from __future__ import annotations

import weakref

import numpy as np

from cchp.core.errors import DataError
from collect.detectors.base import N_KEYPOINTS, DetectorError, DetectorUnavailable, HandDetector, Keypoints2D

HANDS = ("right", "left")
MODELS = ("lite", "full")


def import_mediapipe():
    """The ``mediapipe`` module, checked to be the release the backend was built for;
    :class:`DetectorUnavailable` with the install line when it is not installed."""
    from collect.detectors.mediapipe_setup import INSTALL_HINT, MEDIAPIPE_REQUIREMENT

    try:
        import mediapipe as mp
        from mediapipe.tasks.python import vision  # noqa: F401  (the Tasks API: not in every release)
    except ImportError as e:
        raise DetectorUnavailable(f"the built-in detector needs MediaPipe, which is not installed: {INSTALL_HINT}") from e
    want = MEDIAPIPE_REQUIREMENT.split("==")[1]
    got = getattr(mp, "__version__", "?")
    if got != want:
        raise DetectorUnavailable(f"the built-in detector needs mediapipe {want}, found {got}: {INSTALL_HINT}")
    return mp


class MediaPipeDetector(HandDetector):
    """``model`` 'lite' or 'full'; ``hand`` the commanding hand; ``mirrored``: the cameras' images are
    mirrored (selfie view); ``mode`` 'video' (tracking per camera) or 'image'; ``min_confidence`` MediaPipe's
    detection, presence and tracking thresholds; ``num_hands`` hands tracked (2: both hands, and MediaPipe
    runs its palm detector on every frame in which it sees fewer; 1: one hand, about three times cheaper, and
    while the hand it tracks is the other one, each such frame is searched for both hands, in IMAGE mode)."""

    name = "mediapipe"

    def __init__(self, model: str = "lite", hand: str = "right", mirrored: bool = False, mode: str = "video",
                 min_confidence: float = 0.5, num_hands: int = 1, model_dir=None) -> None:
        from collect.detectors.mediapipe_setup import model_path

        if model not in MODELS:
            raise DataError(f"unknown MediaPipe model {model!r}: use 'lite' or 'full'")
        if hand not in HANDS:
            raise DataError(f"the commanding hand is 'right' or 'left', got {hand!r}")
        if mode not in ("video", "image"):
            raise DataError(f"MediaPipe mode must be 'video' or 'image', got {mode!r}")
        if not 0 < min_confidence < 1 or num_hands < 1:
            raise DataError("min_confidence must be in (0, 1) and num_hands >= 1")
        self.mp = import_mediapipe()
        try:
            self.model_file = model_path(model, model_dir)
        except DataError as e:
            raise DetectorUnavailable(str(e)) from e
        self.model, self.hand, self.mirrored, self.mode = model, hand, bool(mirrored), mode
        self.min_confidence, self.num_hands = float(min_confidence), int(num_hands)
        self.name = f"mediapipe:{model}"
        self._model_bytes = self.model_file.read_bytes()
        self._landmarkers: dict = {}
        weakref.finalize(self, _close_all, self._landmarkers)  # before interpreter exit tears MediaPipe down
        self._last_ms: dict[str, int] = {}
        self._last_wrist: dict[str, np.ndarray] = {}

    def _landmarker(self, cam: str, search: bool = False):
        """Camera ``cam``'s landmarker; ``search``: its IMAGE-mode one looking for two hands (see :meth:`detect`)."""
        lm = self._landmarkers.get((cam, search))
        if lm is None:
            from mediapipe.tasks.python import BaseOptions, vision

            video = self.mode == "video" and not search
            opts = vision.HandLandmarkerOptions(
                base_options=BaseOptions(model_asset_buffer=self._model_bytes),
                running_mode=vision.RunningMode.VIDEO if video else vision.RunningMode.IMAGE,
                num_hands=max(self.num_hands, 2) if search else self.num_hands,
                min_hand_detection_confidence=self.min_confidence,
                min_hand_presence_confidence=self.min_confidence, min_tracking_confidence=self.min_confidence)
            lm = self._landmarkers[(cam, search)] = vision.HandLandmarker.create_from_options(opts)
        return lm

    def _image(self, cam: str, image: np.ndarray):
        """The frame as MediaPipe takes it (RGB); DetectorError for what it cannot take."""
        import cv2

        if image is None or not isinstance(image, np.ndarray) or image.size == 0 or image.ndim not in (2, 3):
            raise DetectorError(f"{cam}: no image to detect hands in (MediaPipe needs the frames' pixels)")
        if image.dtype != np.uint8:
            raise DetectorError(f"{cam}: MediaPipe needs 8-bit images, got {image.dtype}")
        if image.ndim == 2 or image.shape[2] == 1:
            rgb = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
        else:
            rgb = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB)
        return self.mp.Image(image_format=self.mp.ImageFormat.SRGB, data=np.ascontiguousarray(rgb))

    def raw(self, cam: str, t_ns: int, image: np.ndarray, search: bool = False):
        """MediaPipe's own result for one BGR (or grey) frame of camera ``cam`` (``search``: of its IMAGE-mode
        two-hand landmarker)."""
        frame = self._image(cam, image)
        lm = self._landmarker(cam, search)
        if self.mode == "image" or search:
            return lm.detect(frame)
        ms = int(t_ns) // 1_000_000
        last = self._last_ms.get(cam)
        if last is not None and ms <= last:
            ms = last + 1  # VIDEO mode needs increasing timestamps (repeated or reordered capture times)
        self._last_ms[cam] = ms
        return lm.detect_for_video(frame, ms)

    def hands(self, result, width: int, height: int) -> list[tuple[str, float, np.ndarray]]:
        """``(side, handedness score, uv (21, 2) pixels)`` of each hand in ``result``; ``side`` as seen by an
        unmirrored camera (or the mirrored one, with ``mirrored``)."""
        out = []
        for marks, cats in zip(result.hand_landmarks, result.handedness):
            if len(marks) != N_KEYPOINTS or not cats:
                continue
            side = cats[0].category_name.lower()
            if self.mirrored:
                side = "left" if side == "right" else "right"
            uv = np.array([[p.x * width - 0.5, p.y * height - 0.5] for p in marks], dtype=np.float64)
            out.append((side, float(cats[0].score), uv))
        return out

    def detect(self, cam, index, t_ns, image=None) -> Keypoints2D:
        if image is None or not isinstance(image, np.ndarray) or image.size == 0:
            raise DetectorError(f"{cam}: no image to detect hands in (MediaPipe needs the frames' pixels)")
        try:
            result = self.raw(cam, t_ns, image)
        except DetectorError:
            raise
        except Exception as e:  # MediaPipe's own errors: a frame it cannot process
            raise DetectorError(f"{cam}: MediaPipe failed on frame {index}: {e}") from e
        h, w = image.shape[:2]
        found = self.hands(result, w, h)
        mine = [(score, uv) for side, score, uv in found if side == self.hand]
        if not mine and found and self.num_hands == 1 and self.mode == "video":
            # tracking one hand, and it is the other one: look for both in this frame
            try:
                found = self.hands(self.raw(cam, t_ns, image, search=True), w, h)
            except Exception as e:  # noqa: BLE001
                raise DetectorError(f"{cam}: MediaPipe failed on frame {index}: {e}") from e
            mine = [(score, uv) for side, score, uv in found if side == self.hand]
        if not mine:
            self._last_wrist.pop(cam, None)
            return Keypoints2D.missing()
        last = self._last_wrist.get(cam)
        if last is not None and len(mine) > 1:
            score, uv = min(mine, key=lambda su: float(np.hypot(*(su[1][0] - last))))
        else:
            score, uv = max(mine, key=lambda su: su[0])
        self._last_wrist[cam] = uv[0].copy()
        return Keypoints2D(uv, np.full(N_KEYPOINTS, score))

    def close(self) -> None:
        _close_all(self._landmarkers)


def _close_all(landmarkers: dict) -> None:
    for lm in landmarkers.values():
        try:
            lm.close()
        except Exception:  # closing must not hide the error that ended the session
            pass
    landmarkers.clear()
