"""Annotate: recordings -> box twists, hand features, clips; the clip data set format."""

from annotate.dataset import Clip, ClipDataset, Split, write_dataset

__all__ = ["Clip", "ClipDataset", "Split", "write_dataset"]
