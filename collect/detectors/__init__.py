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

from cchp.core.public import lazy_getattr

_PUBLIC = {
    "DetectorError": "collect.detectors.base", "HandDetector": "collect.detectors.base",
    "Keypoints2D": "collect.detectors.base", "NoHandDetector": "collect.detectors.base",
    "OpenPoseJsonDetector": "collect.detectors.openpose", "parse_openpose_json": "collect.detectors.openpose",
    "SyntheticDetector": "collect.detectors.synthetic",
    "MediaPipeDetector": "collect.detectors.mediapipe", "DetectorPool": "collect.detectors.pool",
}
__all__ = sorted(_PUBLIC)
__getattr__ = lazy_getattr(__name__, _PUBLIC)
