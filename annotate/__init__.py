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

from cchp.core.public import lazy_getattr

_PUBLIC = {
    "ClipConfig": "annotate.clips", "clip_windows": "annotate.clips",
    "Clip": "annotate.dataset", "ClipDataset": "annotate.dataset", "Split": "annotate.dataset",
    "write_dataset": "annotate.dataset", "write_truth_dataset": "annotate.truth", "MAX_ABS_COORD_M": "annotate.dataset",
    "DeriveConfig": "annotate.derive", "derive_recording": "annotate.derive", "session_user": "annotate.derive",
    "constant_acceleration": "annotate.filtering", "constant_velocity": "annotate.filtering",
    "rts_smooth": "annotate.filtering", "estimate_lag": "annotate.lag", "resample_keypoints": "annotate.resample",
    "TwistConfig": "annotate.twists", "box_twists": "annotate.twists",
}
__all__ = sorted(_PUBLIC)
__getattr__ = lazy_getattr(__name__, _PUBLIC)
