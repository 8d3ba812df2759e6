"""quality: DTW consistency vetting of users and clips, per-user splits, the five-minute new-user context.

What other stages may use (loaded on first use, so that ``import quality.cli`` stays light):

- :func:`distance_matrix`, :class:`FeatureConfig`, :func:`clip_features` (``quality.dtw``)
- :func:`ttest_ind`, :func:`ttest_ind_result`, :func:`t_cdf`, :func:`t_sf` (``quality.stats``)
- :class:`VetConfig`, :func:`vet_user`, :class:`UserVerdict` (``quality.vet``)
- :func:`vet_dataset`, :func:`write_vetting`, :func:`read_vetting` (``quality.vetting``)
- :class:`SplitConfig`, :func:`make_split` (``quality.splits``)
- :func:`new_user_protocol`, :func:`run_new_user`, :func:`load_context`, :class:`SimulatedSource`,
  :class:`RecordingSource`, :class:`ContextConfig` (``quality.context``)
- the one-sitting flow of ``context new-user --live``: :func:`run_sitting` (``quality.live_wiring``),
  :class:`LiveNewUser`, :class:`SittingConfig` (``quality.live_vetting``), :class:`NewUserPage` (``quality.cue_page``)
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from quality.context import (
        ContextConfig as ContextConfig, RecordingSource as RecordingSource, SimulatedSource as SimulatedSource,
        load_context as load_context, new_user_protocol as new_user_protocol, run_new_user as run_new_user)
    from quality.cue_page import NewUserPage as NewUserPage
    from quality.dtw import (
        FeatureConfig as FeatureConfig, clip_features as clip_features, distance_matrix as distance_matrix)
    from quality.live_wiring import run_sitting as run_sitting
    from quality.live_vetting import LiveNewUser as LiveNewUser, SittingConfig as SittingConfig
    from quality.splits import SplitConfig as SplitConfig, make_split as make_split
    from quality.stats import t_cdf as t_cdf, t_sf as t_sf, ttest_ind as ttest_ind, ttest_ind_result as ttest_ind_result
    from quality.vet import UserVerdict as UserVerdict, VetConfig as VetConfig, vet_user as vet_user
    from quality.vetting import read_vetting as read_vetting, vet_dataset as vet_dataset, write_vetting as write_vetting


if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)

