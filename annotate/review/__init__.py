"""The clip review web app (viser) and its annotations file."""

from annotate.review.store import AnnotationStore, default_path

__all__ = ["AnnotationStore", "default_path"]
