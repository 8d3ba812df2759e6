"""quality: DTW consistency vetting of users and clips, per-user splits, the five-minute new-user context.

What other stages may use (loaded on first use, so that ``import quality.cli`` stays light):

- :func:`distance_matrix`, :class:`FeatureConfig`, :func:`clip_features` (``quality.dtw``)
- :func:`ttest_ind`, :func:`ttest_ind_result`, :func:`t_cdf`, :func:`t_sf` (``quality.stats``)
- :class:`VetConfig`, :func:`vet_user`, :class:`UserVerdict` (``quality.vet``)
- :func:`vet_dataset`, :func:`write_vetting`, :func:`read_vetting` (``quality.vetting``)
- :class:`SplitConfig`, :func:`make_split` (``quality.splits``)
- :func:`new_user_protocol`, :func:`run_new_user`, :func:`load_context`, :class:`SimulatedSource`,
  :class:`RecordingSource`, :class:`ContextConfig` (``quality.context``)
- the one-sitting flow of ``context new-user --live``: :func:`run_sitting` (``quality.live_run``),
  :class:`LiveNewUser`, :class:`SittingConfig` (``quality.live_session``), :class:`NewUserPage` (``quality.cue_page``)
"""

from cchp.core.public import lazy_getattr

_PUBLIC = {
    "distance_matrix": "quality.dtw", "FeatureConfig": "quality.dtw", "clip_features": "quality.dtw",
    "ttest_ind": "quality.stats", "ttest_ind_result": "quality.stats", "t_cdf": "quality.stats", "t_sf": "quality.stats",
    "VetConfig": "quality.vet", "vet_user": "quality.vet", "UserVerdict": "quality.vet",
    "vet_dataset": "quality.vetting", "write_vetting": "quality.vetting", "read_vetting": "quality.vetting",
    "SplitConfig": "quality.splits", "make_split": "quality.splits",
    "new_user_protocol": "quality.context", "run_new_user": "quality.context", "load_context": "quality.context",
    "SimulatedSource": "quality.context", "RecordingSource": "quality.context", "ContextConfig": "quality.context",
    "run_sitting": "quality.live_run", "LiveNewUser": "quality.live_session", "SittingConfig": "quality.live_session",
    "NewUserPage": "quality.cue_page",
}

__all__ = sorted(_PUBLIC)

__getattr__ = lazy_getattr(__name__, _PUBLIC)
