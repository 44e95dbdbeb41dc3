"""The Q-network of skylane's agents (docs/MODEL.md section 7): a shared trunk, a state-value stream, and one
advantage branch per action dimension, after the action-branching architecture of Tavakoli et al. 2018
("Action Branching Architectures for Deep Reinforcement Learning", the BDQ paper) as used by the paper (its
Fig. 2, Section IV-C).

One class covers every learner: BDQN / BDDQN use two branches of unequal sizes (5 transport meta-actions, n_rf
candidate BSs); the DDQN baseline is the same network with a single branch over the 5 * n_rf joint actions,
i.e. a plain dueling network (Wang et al. 2016). The network returns the raw streams; the dueling aggregation
needs the action mask and lives in :mod:`skylane.agents.dqn`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

__all__ = ["BranchingDuelingNet", "Dense"]


def _linear_init_(weight: torch.Tensor, bias: torch.Tensor, fan_in: int) -> None:
    """nn.Linear's default initialisation: weight and bias uniform in +-1/sqrt(fan_in)."""
    bound = 1.0 / math.sqrt(fan_in)
    nn.init.uniform_(weight, -bound, bound)
    nn.init.uniform_(bias, -bound, bound)


class Dense(nn.Module):
    """An affine layer y = x W + b, initialised like nn.Linear.

    The weight is stored as [in, out] rather than nn.Linear's [out, in]: with batch 32 on one CPU core, MKL
    runs this layout's GEMM about 1.7x faster (measured), and the learner is GEMM-bound at the paper's sizes.
    """

    def __init__(self, n_in: int, n_out: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n_in, n_out))
        self.bias = nn.Parameter(torch.empty(n_out))
        _linear_init_(self.weight, self.bias, n_in)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.addmm(self.bias, x, self.weight)


class BranchingDuelingNet(nn.Module):
    """Shared trunk -> (state value V(s), one advantage vector A_d(s, .) per branch).

    The paper's network: trunk 2 x 256 ReLU, a 128-unit value stream, one 128-unit advantage branch per action
    dimension, linear outputs. Branch sizes may differ (5 and n_rf), which is why skylane has its own network.
    The gradient entering the trunk from the D + 1 streams is rescaled by 1 / (D + 1), as the BDQ paper does,
    so that adding branches does not inflate the trunk's effective learning rate.

    ``per_branch_value`` (agent.dqn.value_streams = "per_branch", not in the paper): one value stream V_d(s) per
    branch instead of a shared V(s), D + D streams (and the trunk's gradient scaled by 1 / 2D), so that each
    branch can learn its own return, which split branch rewards need.

    The D + 1 streams are computed together: their hidden layers as one wide layer, their output layers as one
    block-diagonal layer (off-block weights masked to zero, so they neither carry signal nor receive
    gradient). That is exactly D + 1 separate two-layer MLPs, initialised like them, in 2 GEMMs instead of 2
    (D + 1).
    """

    def __init__(
        self,
        obs_dim: int,
        branch_sizes: Sequence[int],
        hidden: Sequence[int] = (256, 256),
        value_hidden: int = 128,
        advantage_hidden: int = 128,
        per_branch_value: bool = False,
    ):
        super().__init__()
        if obs_dim < 1 or not branch_sizes or min(branch_sizes) < 1 or not hidden:
            raise ValueError(
                "need obs_dim >= 1, branch sizes >= 1 and a trunk, "
                f"got {obs_dim}, {tuple(branch_sizes)}, {tuple(hidden)}"
            )
        self.obs_dim = int(obs_dim)
        self.branch_sizes = tuple(int(n) for n in branch_sizes)
        widths = [self.obs_dim, *(int(h) for h in hidden)]
        layers: list[nn.Module] = []
        for n_in, n_out in itertools.pairwise(widths):
            layers += [Dense(n_in, n_out), nn.ReLU()]
        self.trunk = nn.Sequential(*layers)
        n_branches = len(self.branch_sizes)
        self.n_values = n_branches if per_branch_value else 1
        self.trunk_grad_scale = 1.0 / (self.n_values + n_branches)

        stream_in = [int(value_hidden)] * self.n_values + [int(advantage_hidden)] * n_branches
        stream_out = [1] * self.n_values + list(self.branch_sizes)
        self.streams_hidden = Dense(widths[-1], sum(stream_in))
        # the layers followed by a ReLU, in order (a plain list: the modules stay registered where they are)
        self.dense_layers: list[Dense] = [*layers[::2], self.streams_hidden]
        self.streams_out = Dense(sum(stream_in), sum(stream_out))
        block = torch.zeros(sum(stream_in), sum(stream_out))
        with torch.no_grad():
            r = c = 0
            for n_in, n_out in zip(stream_in, stream_out, strict=True):
                block[r : r + n_in, c : c + n_out] = 1.0
                _linear_init_(
                    self.streams_out.weight[r : r + n_in, c : c + n_out],
                    self.streams_out.bias[c : c + n_out],
                    n_in,
                )
                r, c = r + n_in, c + n_out
            self.streams_out.weight.mul_(block)
        self.register_buffer("block_mask", block, persistent=False)
        # advantages padded to the widest branch: column index of each (branch, sub-action) in the output layer;
        # entries past a branch's size repeat its last column (the learner masks them as invalid)
        width = max(self.branch_sizes)
        starts = torch.cumsum(torch.tensor([self.n_values, *self.branch_sizes[:-1]]), 0)
        sizes = torch.tensor(self.branch_sizes)
        index = starts[:, None] + torch.minimum(torch.arange(width)[None, :], sizes[:, None] - 1)
        self.register_buffer("advantage_index", index, persistent=False)
        # and back: the position in the flattened padded tensor [D * width] of each advantage column's own entry
        column = torch.cat([d * width + torch.arange(n) for d, n in enumerate(self.branch_sizes)])
        self.register_buffer("advantage_column", column, persistent=False)
        self._hold_layers()

    def _hold_layers(self) -> None:
        """``layer_params``: (weight, bias) of each dense layer in forward order, the output layer's last, as a plain
        tuple (nn.Module's attribute look-up of a parameter costs about a microsecond, a 32-row ReLU a few); the
        Parameters themselves, so that in-place updates and ``.data`` moves (the flat buffers) keep them current."""
        self.layer_params = tuple(
            (layer.weight, layer.bias) for layer in [*self.dense_layers, self.streams_out]
        )

    def _apply(self, fn: Any, *args: Any, **kwargs: Any) -> BranchingDuelingNet:
        """nn.Module's ``_apply`` (``.to``, ``.float``, ...), then the held parameters again (a conversion may make
        new Parameters)."""
        module = super()._apply(fn, *args, **kwargs)
        self._hold_layers()
        return module

    def hidden(self, obs: torch.Tensor, inputs: list[torch.Tensor] | None = None) -> torch.Tensor:
        """The streams' hidden activations [B, sum of stream widths]; each ReLU layer's input is appended to
        ``inputs`` where given (what a backward needs)."""
        x = obs
        for weight, bias in self.layer_params[:-1]:
            if inputs is not None:
                inputs.append(x)
            # Dense.forward's call, without the module-call machinery (hooks), which costs more than a 32-row ReLU
            x = torch.addmm(bias, x, weight).relu_()
        return x

    def output_weight(self) -> torch.Tensor:
        """The block-diagonal output layer's weight, off-block entries zeroed."""
        return self.layer_params[-1][0] * self.block_mask

    def output(self, hidden: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
        """The D + 1 streams' outputs [B, n_values + sum of branch sizes] (the block-diagonal layer); ``weight``: its
        :meth:`output_weight`, where a caller reuses it."""
        return torch.addmm(
            self.layer_params[-1][1], hidden, self.output_weight() if weight is None else weight
        )

    def heads(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Output columns -> (V [B, 1, 1] shared, or [B, D, 1] per branch; A [B, D, width]): A[:, d, :n_d] is
        branch d's advantages, the rest padding."""
        return out[:, : self.n_values, None], out[:, self.advantage_index]

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``obs`` [B, obs_dim] -> :meth:`heads` of the output."""
        return self.heads(self.output(self.hidden(obs)))
