"""annotate: recordings -> box twists, hand keypoints on the clip time base, clips; the clip data set format.

What other stages may use (everything else in ``annotate`` is private to it):

- the clip data set (docs/dataset-format.md): :class:`Clip`, :class:`ClipDataset`, :class:`Split`,
  :func:`write_dataset`, :data:`MAX_ABS_COORD_M` (the physical range of keypoints, m); :func:`write_truth_dataset` (the synthetic generator's truth as a data set);
- :func:`rts_smooth` (filterpy-compatible batched Kalman/RTS), :func:`constant_velocity`,
  :func:`constant_acceleration`;
- :func:`box_twists` / :class:`TwistConfig`: world-frame box twists (m/s, rad/s) from tracked poses;
- :func:`derive_recording` / :class:`DeriveConfig`: a recording -> clips; :func:`session_user`;
- :func:`estimate_lag`; :func:`clip_windows` / :class:`ClipConfig`; :func:`resample_keypoints`.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from annotate.clips import ClipConfig as ClipConfig, clip_windows as clip_windows
    from annotate.dataset import (
        Clip as Clip, ClipDataset as ClipDataset, MAX_ABS_COORD_M as MAX_ABS_COORD_M, Split as Split,
        write_dataset as write_dataset)
    from annotate.derive import (
        DeriveConfig as DeriveConfig, derive_recording as derive_recording, session_user as session_user)
    from annotate.filtering import (
        constant_acceleration as constant_acceleration, constant_velocity as constant_velocity,
        rts_smooth as rts_smooth)
    from annotate.lag import estimate_lag as estimate_lag
    from annotate.resample import resample_keypoints as resample_keypoints
    from annotate.truth import write_truth_dataset as write_truth_dataset
    from annotate.twists import TwistConfig as TwistConfig, box_twists as box_twists

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
