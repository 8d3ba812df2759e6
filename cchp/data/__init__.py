"""A clip data set and a split as the models' arrays (reads :mod:`annotate`'s data sets).

- :func:`load_split_data` -> :class:`SplitData`; :func:`draw_context`, the paper's context draw;
  :func:`validation_split`, training's held-back clips (:mod:`cchp.data.split`).

Loading a model needs none of this: a checkpoint's normaliser is :class:`cchp.features.Normaliser`.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face as a type checker sees it (the same names as _PUBLIC)
    from cchp.data.split import (
        SplitData as SplitData, draw_context as draw_context, file_hash as file_hash,
        load_split_data as load_split_data, matching_ids as matching_ids, validation_split as validation_split)

_PUBLIC = {
    "SplitData": "cchp.data.split", "draw_context": "cchp.data.split", "file_hash": "cchp.data.split",
    "load_split_data": "cchp.data.split", "matching_ids": "cchp.data.split",
    "validation_split": "cchp.data.split",
}
__all__ = sorted(_PUBLIC)
if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__, _PUBLIC)
