"""The two layer types of the networks: a plain MLP and G independent MLPs on one input (the six twist heads)."""

from __future__ import annotations

import math

import torch
from torch import nn


def mlp(sizes: list[int], last_relu: bool) -> nn.Sequential:
    """Linear layers ``sizes[0] -> ... -> sizes[-1]`` with ReLU after each hidden layer (and the last if asked)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class GroupedMLP(nn.Module):
    """``G`` independent MLPs applied to the same input: x (N, in) -> (N, G, out), ReLU between layers.

    :meth:`prepared` lays the first layer's weights out once as one (in, G * out0) matrix, so
    that a caller running many small batches (the decoder's time steps) does not redo it each
    call; :meth:`apply_prepared` then gives exactly :meth:`forward`'s values (it is not named ``apply``,
    which would hide :meth:`torch.nn.Module.apply`).
    """

    def __init__(self, groups: int, sizes: list[int]) -> None:
        super().__init__()
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(a)
            self.weights.append(nn.Parameter(torch.empty(groups, a, b).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(groups, b).uniform_(-bound, bound)))

    def prepared(self) -> tuple:
        """(first layer (in, G * out0), its bias (G, 1, out0), the later layers as ((G, in, out), (G, 1, out)))."""
        w0 = self.weights[0]
        g, i, o = w0.shape
        later = tuple((w, b[:, None, :]) for w, b in zip(self.weights[1:], self.biases[1:]))
        return w0.permute(1, 0, 2).reshape(i, g * o), self.biases[0][:, None, :], later

    @staticmethod
    def apply_prepared(prepared: tuple, x: torch.Tensor) -> torch.Tensor:
        """The MLPs on x (N, in) with weights from :meth:`prepared` -> (N, G, out)."""
        w0, b0, later = prepared
        g, o = b0.shape[0], b0.shape[2]
        h = (x @ w0).reshape(-1, g, o).transpose(0, 1)  # (G, N, out0)
        h = h + b0
        for w, b in later:
            h = torch.baddbmm(b, torch.relu(h), w)
        return h.transpose(0, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.apply_prepared(self.prepared(), x)
