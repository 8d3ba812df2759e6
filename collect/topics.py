"""Topic names of a recording, shared by the recorder, the synthesiser and every reader.

``{cam}`` is a camera name from the calibration (``cam0``, ``cam1``).
"""

from __future__ import annotations

#: foxglove.CompressedImage, JPEG frames (``--save-images`` only)
IMAGE = "/{cam}/image"
#: foxglove.CameraCalibration, once per camera at the start
CAMERA_CALIBRATION = "/{cam}/calibration"
#: cchp.HandKeypoints2D, per camera frame
HAND_2D = "/{cam}/hand2d"
#: cchp.ArucoDetections, per camera frame
ARUCO = "/{cam}/aruco"
#: cchp.HandKeypoints3D, triangulated 21 keypoints (world frame), per frame pair
HAND_3D = "/hand/keypoints"
#: cchp.BoxTrack, fused box pose with quality flags, per frame pair (pose null when lost)
BOX_TRACK = "/box/track"
#: foxglove.PoseInFrame, valid box poses only (for viewers)
BOX_POSE = "/box/pose"
#: foxglove.FrameTransform: world->box and world->camera transforms (for viewers)
TF = "/tf"
#: foxglove.SceneUpdate: hand skeleton spheres and bone lines (for viewers)
HAND_SCENE = "/hand/scene"
#: cchp.Cue: cue start / end events
CUE = "/cue"
#: cchp.Health: dropped / duplicated / late frames, stalled cameras, detector errors
HEALTH = "/health"
#: synthetic recordings only: ground truth (cchp.TruthTwist, cchp.TruthStyle)
TRUTH_TWIST = "/truth/twist"
TRUTH_HAND = "/truth/hand"
TRUTH_STYLE = "/truth/style"


def per_camera(template: str, cam: str) -> str:
    """Fill a ``{cam}`` template: ``per_camera(HAND_2D, 'cam0') == '/cam0/hand2d'``."""
    return template.format(cam=cam)
