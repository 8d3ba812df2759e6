"""GroupedMLP: the prepared form gives forward's values, and the module keeps torch's Module.apply."""

import torch
from torch import nn

from cchp.model.layers import GroupedMLP


def test_prepared_form_equals_forward():
    torch.manual_seed(0)
    m = GroupedMLP(3, [5, 4, 2])
    x = torch.randn(7, 5)
    assert torch.equal(GroupedMLP.apply_prepared(m.prepared(), x), m(x))


def test_module_apply_reaches_a_grouped_mlp():
    """nn.Module.apply(fn) visits every submodule; a GroupedMLP once hid it with a staticmethod of the same
    name (apply(fn) on a model holding one raised TypeError)."""
    seen = []
    net = nn.Sequential(GroupedMLP(2, [3, 4]), nn.ReLU())
    assert net.apply(lambda mod: seen.append(type(mod).__name__)) is net
    assert seen[-3:] == ["GroupedMLP", "ReLU", "Sequential"]  # children first (its ParameterLists before it)
