"""cchp.model.threads.one_thread: one intra-op thread inside, the caller's count restored after, even on error."""

import pytest
import torch

from cchp.model.threads import one_thread


def test_one_thread_inside_and_the_count_restored_after():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with one_thread():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
        with pytest.raises(RuntimeError):
            with one_thread():
                raise RuntimeError("boom")
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
