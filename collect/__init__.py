"""collect stage: cameras, calibration, detections, and the MCAP recording format.

Public names other stages may use are re-exported here; everything else in
``collect`` is private to the stage.
"""

from collect.recording import Message, Recording, RecordingError, RecordingWriter, open_recording
from collect.streams import (
    BoxTrackArrays,
    CueEvent,
    read_box_track,
    read_cues,
    read_hand2d,
    read_hand3d,
    read_truth_hand,
    read_truth_style,
    read_truth_twist,
)

__all__ = [
    "BoxTrackArrays",
    "CueEvent",
    "Message",
    "Recording",
    "RecordingError",
    "RecordingWriter",
    "open_recording",
    "read_box_track",
    "read_cues",
    "read_hand2d",
    "read_hand3d",
    "read_truth_hand",
    "read_truth_style",
    "read_truth_twist",
]
