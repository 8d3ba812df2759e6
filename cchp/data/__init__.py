"""A clip data set and a split as the models' arrays (reads :mod:`annotate`'s data sets).

- :func:`load_split_data` -> :class:`SplitData`; :func:`draw_context`, the paper's context draw;
  :func:`validation_split`, training's held-back clips (:mod:`cchp.data.split`).

Loading a model needs none of this: a checkpoint's normaliser is :class:`cchp.features.Normaliser`.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.data.split import (
        SplitData as SplitData, draw_context as draw_context, load_split_data as load_split_data,
        matching_ids as matching_ids, validation_split as validation_split)

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
