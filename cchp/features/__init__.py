"""What a model reads: hand features and clips as arrays (the model side's lowest layer; no data set, no torch).

- :mod:`cchp.features.hand`: the 198 features of a hand's keypoints, for a whole clip
  (:func:`clip_features`) or a frame at a time (:class:`FeatureStream`), the feature set's name
  :data:`FEATURE_VERSION`;
- :mod:`cchp.features.clips`: :class:`ClipArrays`, the :class:`Normaliser`, a batch of targets with
  their contexts (:func:`make_batch`), the training remap (:func:`random_remap`) and Table I's Noisy
  perturbation (:func:`hand_noise`).
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.features.clips import (
        ClipArrays as ClipArrays, Normaliser as Normaliser, REMAP_KINDS as REMAP_KINDS, hand_noise as hand_noise,
        make_batch as make_batch, pad_stack as pad_stack, random_remap as random_remap)
    from cchp.features.hand import (
        FEATURE_VERSION as FEATURE_VERSION, FeatureStream as FeatureStream, N_FEATURES as N_FEATURES,
        check_feature_version as check_feature_version, check_keypoints as check_keypoints,
        clip_features as clip_features)

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
