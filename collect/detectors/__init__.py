"""2D hand keypoint detector backends behind one interface (:class:`HandDetector`).

- :class:`OpenPoseJsonDetector`: OpenPose's per-frame ``*_keypoints.json``
  files, from a finished folder or one being written live.
- :class:`SyntheticDetector`: projections of known 3D keypoints with noise and
  dropouts (tests, benchmarks, rendered recordings).
"""

from collect.detectors.base import DetectorError, HandDetector, Keypoints2D, NoHandDetector
from collect.detectors.openpose import OpenPoseJsonDetector, parse_openpose_json
from collect.detectors.synthetic import SyntheticDetector

__all__ = ["DetectorError", "HandDetector", "Keypoints2D", "NoHandDetector", "OpenPoseJsonDetector", "SyntheticDetector",
           "parse_openpose_json"]
