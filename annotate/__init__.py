"""Annotate: recordings -> box twists, hand keypoints on the clip time base, clips; the clip data set format.

Public names (everything else in ``annotate`` is private to the stage):

- the clip data set: :class:`Clip`, :class:`ClipDataset`, :class:`Split`, :func:`write_dataset`;
- :func:`rts_smooth` (filterpy-compatible batched Kalman/RTS), :func:`constant_velocity`,
  :func:`constant_acceleration`;
- :func:`box_twists` / :class:`TwistConfig`: world-frame box twists from tracked poses;
- :func:`derive_recording` / :class:`DeriveConfig`: recordings -> clips (``annotate.derive.derive``
  writes a whole data set);
- :func:`estimate_lag`; :func:`clip_windows` / :class:`ClipConfig`.
"""

from annotate.clips import ClipConfig, clip_windows
from annotate.dataset import Clip, ClipDataset, Split, write_dataset
from annotate.derive import DeriveConfig, derive_recording
from annotate.filtering import constant_acceleration, constant_velocity, rts_smooth
from annotate.lag import estimate_lag
from annotate.twists import TwistConfig, box_twists

__all__ = ["Clip", "ClipConfig", "ClipDataset", "DeriveConfig", "Split", "TwistConfig", "box_twists",
           "clip_windows", "constant_acceleration", "constant_velocity", "derive_recording",
           "estimate_lag", "rts_smooth", "write_dataset"]
