"""The messages of one tracked frame pair, as every writer of a recording gives them to
:meth:`collect.recording.RecordingWriter.write_all`: ``(topic, schema_name, JSON bytes)``.

- the hand (:func:`hand_messages`): ``/hand/keypoints`` (cchp.HandKeypoints3D) and, with ``scene``, its
  skeleton on ``/hand/scene`` (foxglove.SceneUpdate), the two sharing each coordinate's text;
- the box (:func:`box_messages`): ``/box/track`` (cchp.BoxTrack) and, for a valid pose with
  ``viz_topics``, ``/box/pose`` (foxglove.PoseInFrame) and the world -> box ``/tf``.

The messages themselves are built by :mod:`collect.messages` (``cchp.*``) and
:mod:`collect.foxglove_messages` (``foxglove.*``); this module says which of them a frame pair makes.
"""

from __future__ import annotations

from typing import Any

from collect import foxglove_messages, messages, topics
from collect.mcap_writer import encode_message


def hand_messages(t_ns: int, xyz: Any, conf: Any, reproj: Any = None, *,
                  scene: bool = True) -> list[tuple[str, str, bytes]]:
    """One triangulated hand frame: ``xyz`` (21, 3) metres, world frame, NaN = missing; ``conf``,
    ``reproj`` (21,) (``reproj`` None: unknown)."""
    reprs = messages.keypoint_reprs(xyz)
    out = [(topics.HAND_3D, "cchp.HandKeypoints3D", messages.hand3d_message_json(t_ns, xyz, conf, reproj, reprs))]
    if scene:
        out.append((topics.HAND_SCENE, "foxglove.SceneUpdate", foxglove_messages.hand_scene_update_json(t_ns, xyz, reprs)))
    return out


def box_messages(t_ns: int, position: Any, quat_xyzw: Any, n_markers: int, reproj_px: float | None,
                 flags: Any = (), *, viz_topics: bool = True,
                 n_rejected: int | None = None) -> list[tuple[str, str, bytes]]:
    """One box track: ``position`` (3,) m, ``quat_xyzw`` (4,), world frame (either None: not tracked);
    ``n_rejected``: marker observations rejected as outliers (None: not recorded)."""
    msg = messages.box_track_message(t_ns, position, quat_xyzw, n_markers, reproj_px, flags, n_rejected)
    out = [(topics.BOX_TRACK, "cchp.BoxTrack", encode_message(msg))]
    if viz_topics and msg["valid"]:
        out.append((topics.BOX_POSE, "foxglove.PoseInFrame",
                    encode_message(foxglove_messages.box_pose_in_frame(t_ns, position, quat_xyzw))))
        out.append((topics.TF, "foxglove.FrameTransform",
                    encode_message(foxglove_messages.box_frame_transform(t_ns, position, quat_xyzw))))
    return out
