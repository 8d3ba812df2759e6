"""cchp.model.threads: one_thread, and row_parallel with the training step it splits (CCHPNet.backward_in_parts).

- one_thread: one intra-op thread inside, the caller's count restored after, even on error;
- row_parallel: the halves run on two threads at once when torch has two, in row order, the same results on
  one thread as on two, the caller's grad mode on both threads;
- batch_rows: a half batch's contexts are the whole batch's, re-indexed into the smaller pool;
- backward_in_parts: the gradients and terms of loss().backward() to float rounding, the same random draws,
  bit for bit the same on one thread as on two.
"""

import importlib.util
import pathlib
import threading

import pytest
import torch

from cchp.data.split import load_split_data
from cchp.features.clips import Normaliser, batch_rows
from cchp.model import CCHPConfig, CCHPNet
from cchp.model.threads import one_thread, row_parallel, row_parts
from cchp.training import ContextSampler, SamplerConfig

_spec = importlib.util.spec_from_file_location("threads_toy_clips", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)

TINY = dict(hidden=16, d_z=4, f_hand=(16, 8), f_phi=(16,), f_y=(16, 8), key_dim=8)


@pytest.fixture
def threads():
    """Sets torch's thread count for a test, restoring it after."""
    before = torch.get_num_threads()
    yield torch.set_num_threads
    torch.set_num_threads(before)


def test_one_thread_inside_and_the_count_restored_after(threads):
    threads(2)
    with one_thread():
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == 2
    with pytest.raises(RuntimeError):
        with one_thread():
            raise RuntimeError("boom")
    assert torch.get_num_threads() == 2


def test_row_parts_halves_from_sixteen_rows_and_one_part_below():
    like = torch.zeros(1)
    assert row_parts(32, like) == [slice(0, 16), slice(16, 32)]
    assert row_parts(17, like) == [slice(0, 8), slice(8, 17)]
    assert row_parts(15, like) == [slice(0, 15)]


def test_row_parallel_runs_the_halves_at_once_in_row_order_with_the_callers_grad_mode(threads):
    threads(2)
    barrier = threading.Barrier(2, timeout=10)  # both halves must be running at the same time to pass it
    seen = []

    def half(rows: slice):
        barrier.wait()
        seen.append((torch.get_num_threads(), torch.is_grad_enabled()))
        return rows.start

    with torch.no_grad():
        assert row_parallel(half, 32, torch.zeros(1)) == [0, 16]
    assert seen == [(1, False), (1, False)] and torch.get_num_threads() == 2


def test_row_parallel_on_one_thread_runs_the_same_halves_in_turn(threads):
    threads(1)
    names = []
    assert row_parallel(lambda r: names.append(threading.current_thread().name) or (r.start, r.stop), 20,
                        torch.zeros(1)) == [(0, 10), (10, 20)]
    assert names == [threading.current_thread().name] * 2


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root, _ = toy.make_dataset(tmp_path_factory.mktemp("toy"), n_users=4, clips_per_user=8, n=20)
    data = load_split_data(root, "toy")
    cfg = SamplerConfig(p_match=0.5, context_clips=3, batch_size=16, noise_var=1e-6, remap_p=0.5)
    return ContextSampler(data.train, data.train, Normaliser.fit(data.train), cfg, seed=2).batch()


def test_a_half_batch_keeps_each_targets_context(batch):
    half = batch_rows(batch, slice(8, 16))
    idx, new = batch["ctx_index"][8:], half["ctx_index"]
    assert half["feat"].shape[0] == 8 and half["pool_feat"].shape[0] < batch["pool_feat"].shape[0]
    assert torch.equal(idx >= 0, new >= 0)
    for key in ("pool_feat", "pool_y", "pool_mask"):
        assert torch.equal(half[key][new.clamp_min(0)][new >= 0], batch[key][idx.clamp_min(0)][idx >= 0])
    assert torch.equal(half["y"], batch["y"][8:]) and half["feat"].shape[1] == batch["feat"].shape[1]


def _grads(net, batch, p_tf, split: bool):
    net.zero_grad(set_to_none=True)
    gen = torch.Generator().manual_seed(3)
    if split:
        terms = net.backward_in_parts(batch, p_tf, gen)
    else:
        loss, terms = net.loss(batch, p_tf, gen)
        loss.backward()
    return terms, {k: p.grad.clone() for k, p in net.named_parameters() if p.grad is not None}, gen.get_state()


@pytest.mark.parametrize("p_tf", [0.0, 0.5])
@pytest.mark.parametrize("autoregressive", [True, False])
def test_backward_in_parts_gives_the_whole_batchs_gradients_and_draws(batch, threads, p_tf, autoregressive):
    threads(2)
    torch.manual_seed(0)
    net = CCHPNet(CCHPConfig(**TINY, autoregressive=autoregressive))
    whole_terms, whole, whole_gen = _grads(net, batch, p_tf, split=False)
    terms, split, gen = _grads(net, batch, p_tf, split=True)
    assert torch.equal(gen, whole_gen)  # the same random numbers were drawn
    assert sorted(split) == sorted(whole) and len(whole) > 10
    for k in whole:
        torch.testing.assert_close(split[k], whole[k], rtol=1e-4, atol=1e-6, msg=k)
    assert terms == pytest.approx(whole_terms, rel=1e-5, abs=1e-9)
    threads(1)
    one_terms, one, _ = _grads(net, batch, p_tf, split=True)
    assert one_terms == terms and all(torch.equal(one[k], split[k]) for k in split)
