"""DDP on CPU (gloo), 2 processes: gradients agree across ranks and equal the mean of the ranks' own gradients;
``train`` under torchrun-style environment variables ends with identical weights on both ranks."""

import importlib.util
import os
import pathlib
import socket

import pytest
import torch
import torch.multiprocessing as mp

_spec = importlib.util.spec_from_file_location("h6_toy_clips_d", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)

TINY = dict(hidden=8, d_z=4, f_hand=(8, 8), f_phi=(8,), f_y=(8,), key_dim=4)
pytestmark = pytest.mark.slow


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _batch(root, rank):
    from cchp.features.clips import Normaliser
    from cchp.data.split import load_split_data
    from cchp.training import ContextSampler, SamplerConfig

    d = load_split_data(root, "toy")
    return ContextSampler(d.train, d.train, Normaliser.fit(d.train), SamplerConfig(batch_size=4, context_clips=2),
                          seed=rank).batch()


def _grads(rank, root, ddp):
    from cchp.model import CCHPConfig, CCHPNet
    from cchp.training import LossModule

    torch.manual_seed(0)
    net = CCHPNet(CCHPConfig(**TINY))
    mod = LossModule(net)
    if ddp:
        from torch.nn.parallel import DistributedDataParallel
        mod = DistributedDataParallel(mod)
    loss, _ = mod(_batch(root, rank), 0.5, torch.Generator().manual_seed(rank))
    loss.backward()
    return [p.grad.detach().clone() for p in net.parameters()]


def _worker(rank, world, port, root, out):
    import torch.distributed as dist

    torch.set_num_threads(1)
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world))
    dist.init_process_group("gloo", rank=rank, world_size=world)
    torch.save(_grads(rank, root, ddp=True), f"{out}/grads{rank}.pt")
    from cchp.data.split import load_split_data
    from cchp.training import SamplerConfig, TrainConfig, train

    res = train(load_split_data(root, "toy"), TrainConfig(model="cchp", max_steps=3, val_every=3, model_overrides=TINY,
                                                         sampler=SamplerConfig(batch_size=4, context_clips=2)),
                f"{out}/m.pt", show_progress=False)
    torch.save(res.model.net.state_dict(), f"{out}/final{rank}.pt")
    dist.destroy_process_group()


def test_ddp_gradients_agree(tmp_path):
    torch.set_num_threads(1)
    root, _ = toy.make_dataset(tmp_path / "ds", n_users=3, clips_per_user=8, n=12)
    mp.spawn(_worker, args=(2, _port(), str(root), str(tmp_path)), nprocs=2, join=True)
    g0, g1 = torch.load(tmp_path / "grads0.pt"), torch.load(tmp_path / "grads1.pt")
    ref = [(a + b) / 2 for a, b in zip(_grads(0, root, False), _grads(1, root, False))]
    for a, b, r in zip(g0, g1, ref):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
        torch.testing.assert_close(a, r, rtol=1e-4, atol=1e-6)
    f0, f1 = torch.load(tmp_path / "final0.pt"), torch.load(tmp_path / "final1.pt")
    for k in f0:
        torch.testing.assert_close(f0[k], f1[k], rtol=0, atol=0)
    assert (tmp_path / "m.pt").exists()
