"""The clip review web app (viser) and its annotations file (:class:`AnnotationStore`)."""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from annotate.review.store import (
        AnnotationStore as AnnotationStore, apply_annotations as apply_annotations, default_path as default_path)

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
