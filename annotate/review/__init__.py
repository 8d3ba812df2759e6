"""The clip review web app (viser) and its annotations file (:class:`AnnotationStore`)."""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face as a type checker sees it (the same names as _PUBLIC)
    from annotate.review.store import (
        AnnotationStore as AnnotationStore, apply_annotations as apply_annotations, default_path as default_path)

_PUBLIC = {"AnnotationStore": "annotate.review.store", "apply_annotations": "annotate.review.store",
           "default_path": "annotate.review.store"}
__all__ = sorted(_PUBLIC)
if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__, _PUBLIC)
