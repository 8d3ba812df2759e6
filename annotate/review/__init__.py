"""The clip review web app (viser) and its annotations file (:class:`AnnotationStore`)."""

from cchp.core.public import lazy_getattr

_PUBLIC = {"AnnotationStore": "annotate.review.store", "apply_annotations": "annotate.review.store",
           "default_path": "annotate.review.store"}
__all__ = sorted(_PUBLIC)
__getattr__ = lazy_getattr(__name__, _PUBLIC)
