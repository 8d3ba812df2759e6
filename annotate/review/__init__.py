"""The clip review web app (viser) and its annotations file."""

from annotate.review.store import AnnotationStore, apply_annotations, default_path

__all__ = ["AnnotationStore", "apply_annotations", "default_path"]
