"""2D hand keypoint detector backends behind one interface (:class:`HandDetector`).

- :class:`MediaPipeDetector`: the built-in detector, MediaPipe's hand landmarker on the frames themselves
  (``--detector mediapipe[:lite|full]``; docs/detectors.md); :class:`DetectorPool` runs it in a process per
  camera, fed as frames arrive, dropping and counting the frames it cannot take in time.
- :class:`OpenPoseJsonDetector`: OpenPose's per-frame ``*_keypoints.json``
  files, from a finished folder or one being written live (:func:`parse_openpose_json`).
- :class:`SyntheticDetector`: projections of known 3D keypoints with noise and
  dropouts (tests, benchmarks, rendered recordings).
- :class:`NoHandDetector`; :class:`Keypoints2D` (what a detector returns); :class:`DetectorError`.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from collect.detectors.base import (
        DetectorError as DetectorError, HandDetector as HandDetector, Keypoints2D as Keypoints2D,
        NoHandDetector as NoHandDetector)
    from collect.detectors.mediapipe import MediaPipeDetector as MediaPipeDetector
    from collect.detectors.openpose import (
        OpenPoseJsonDetector as OpenPoseJsonDetector, parse_openpose_json as parse_openpose_json)
    from collect.detectors.pool import DetectorPool as DetectorPool
    from collect.detectors.synthetic import SyntheticDetector as SyntheticDetector

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
