"""The building blocks of every covermove network: the activation, MLPs, the sparse first layer, weighted-hot
embeddings and set pooling. Change the activation or the pooling here, and every policy and critic follows.

* :class:`SparseLinear` is ``nn.Linear`` for inputs that are mostly zeros: it takes a dense ``(B, in)`` tensor or a
  :class:`SparseObs` (a few non-zero cells per row) and gives the same values and gradients, without multiplying
  by the zeros. The centralised learner's weighted-hot observations reach their first layer this way.
* :class:`WeightedHot` is ``nn.Linear(cells, out, bias=False)`` applied to the weighted-hot code of a value
  (docs/model.md §6.1), computed as two table rows mixed by the value's fraction: the per-robot policy reads
  positions this way, and it exports to ONNX.
* :func:`pool` summarises a set (teammates, adversaries, robots of a team) whatever its size.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F


def activate(x: torch.Tensor) -> torch.Tensor:
    """The hidden activation of every network (actors, critics, encoders): ``tanh``, taken in place — it always
    follows a layer or a sum whose output serves nothing else (the same numbers, one buffer fewer)."""
    return x.tanh_()


class Activation(nn.Module):
    """:func:`activate` as a module, for :func:`mlp`."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return activate(x)


def linear(inputs: int, outputs: int, gain: float = math.sqrt(2), bias: bool = True) -> nn.Linear:
    """A linear layer with orthogonal weights of the given gain and zero bias (PPO's usual initialisation)."""
    layer = nn.Linear(inputs, outputs, bias=bias)
    nn.init.orthogonal_(layer.weight, gain)
    if bias:
        nn.init.zeros_(layer.bias)
    return layer


def mlp(
    inputs: int, hidden: int, layers: int, outputs: int, out_gain: float, first: nn.Module | None = None
) -> nn.Sequential:
    """``layers`` hidden layers of width ``hidden`` with :data:`Activation`, then a linear output layer.

    ``first`` replaces the first linear layer (for example by a :class:`SparseLinear` of the same shape).
    """
    parts: list[nn.Module] = []
    width = inputs
    for index in range(layers):
        parts += [first if index == 0 and first is not None else linear(width, hidden), Activation()]
        width = hidden
    parts.append(linear(width, outputs, out_gain))
    return nn.Sequential(*parts)


class SparseObs:
    """A batch of observations in compact form: ``index`` ``(B, K)`` (int64) holds the columns of the dense
    observation that may be non-zero, ``weight`` ``(B, K)`` (float32) their values; the dense row is
    ``Σ_k weight[b, k]·e_{index[b, k]}``."""

    __slots__ = ("index", "weight")

    def __init__(self, index: torch.Tensor, weight: torch.Tensor) -> None:
        self.index, self.weight = index, weight

    def __len__(self) -> int:
        return self.index.shape[0]

    def __getitem__(self, rows: Any) -> SparseObs:
        return SparseObs(self.index[rows], self.weight[rows])

    def to(self, device: torch.device | str) -> SparseObs:
        return SparseObs(self.index.to(device), self.weight.to(device))

    def reshape(self, *shape: int) -> SparseObs:
        """Reshape the leading (row) axes, keeping the ``K`` entries of each row."""
        width = self.index.shape[-1]
        return SparseObs(self.index.reshape(*shape, width), self.weight.reshape(*shape, width))

    def dense(self, dim: int) -> torch.Tensor:
        """The dense observation ``(B, dim)``."""
        out = torch.zeros((len(self), dim), dtype=self.weight.dtype, device=self.weight.device)
        return out.scatter_add_(1, self.index, self.weight)


ZERO_DROP = 0.75
"""With gradients on, zero weights are left out of the gather when at most this fraction of entries is non-zero
(measured on M2: D-PPO, half of them zero, gains; H-PPO, about a tenth, loses to the cost of the selection)."""


class SparseLinear(nn.Module):
    """``nn.Linear(in_features, out_features)`` whose input may be a :class:`SparseObs`.

    The weights are stored as one table ``(in_features + 1, out_features)``, a row per input cell and a last row
    of biases, so that a sparse row is a weighted gather-sum of the rows it names plus the bias row
    (``embedding_bag(mode="sum", per_sample_weights=…)``): the dense layer ``x·W + b``, the same function and the
    same gradients up to float rounding. Its gradient is another gather (:class:`_WeightedGather`), not a scatter
    into a table of zeros.
    """

    def __init__(self, in_features: int, out_features: int) -> None:
        super().__init__()
        self.in_features, self.out_features = in_features, out_features
        dense = linear(in_features, out_features)
        self.table = nn.Parameter(torch.cat([dense.weight.detach().t(), dense.bias.detach()[None]]).contiguous())

    @property
    def weight(self) -> torch.Tensor:
        """The weight as ``nn.Linear`` holds it, ``(out, in)``."""
        return self.table[:-1].t()

    @property
    def bias(self) -> torch.Tensor:
        return self.table[-1]

    def forward(self, x: torch.Tensor | SparseObs) -> torch.Tensor:
        if not isinstance(x, SparseObs):
            return torch.addmm(self.table[-1], x, self.table[:-1])
        if torch.onnx.is_in_onnx_export():  # ONNX has no weighted bag: scatter into the dense row
            return self(x.weight.new_zeros((x.index.shape[0], self.in_features)).scatter_add(1, x.index, x.weight))
        index, weight = x.index, x.weight
        rows, cells = index.shape[0], self.table[:-1]
        if torch.is_grad_enabled():
            keep = weight != 0
            if int(keep.sum()) <= ZERO_DROP * keep.numel():  # zeros add nothing: leave them out (same sums)
                offsets = index.new_zeros(rows + 1)
                torch.cumsum(keep.sum(dim=1), dim=0, out=offsets[1:])
                return _WeightedGather.apply(cells, index[keep], offsets, weight[keep]) + self.table[-1]
        width = index.shape[1]
        offsets = torch.arange(0, rows * width + 1, width, dtype=index.dtype, device=index.device)
        return _WeightedGather.apply(cells, index.reshape(-1), offsets, weight.reshape(-1)) + self.table[-1]

    def extra_repr(self) -> str:
        return f"in_features={self.in_features}, out_features={self.out_features}"


class _WeightedGather(torch.autograd.Function):
    """``out[b] = Σ_{e ∈ bag b} weight[e]·table[index[e]]`` (bags delimited by ``offsets``, ``(B + 1,)``). The
    table's gradient is another such gather: the entries sorted by row (stably), then each row's weighted sum of the
    output gradients of its bags — the sum ``embedding_bag``'s own backward makes, without its scatter into zeros."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, table: torch.Tensor, index: torch.Tensor, offsets: torch.Tensor, weight: torch.Tensor
    ) -> torch.Tensor:
        ctx.save_for_backward(index, offsets, weight)
        ctx.rows = table.shape[0]
        return _bags(index, table, offsets, weight)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, None, None, None]:  # type: ignore[override]
        if not ctx.needs_input_grad[0]:
            return None, None, None, None
        index, offsets, weight = ctx.saved_tensors
        _, order = torch.sort(index.int(), stable=True)  # 32-bit keys sort twice as fast
        bags = torch.repeat_interleave(torch.arange(len(offsets) - 1, device=index.device), offsets.diff())[order]
        per_row = index.new_zeros(ctx.rows + 1)
        torch.cumsum(torch.bincount(index, minlength=ctx.rows), dim=0, out=per_row[1:])
        return _bags(bags, grad.contiguous(), per_row, weight[order]), None, None, None


def _bags(index: torch.Tensor, table: torch.Tensor, offsets: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    return F.embedding_bag(index, table, offsets, mode="sum", per_sample_weights=weight, include_last_offset=True)


def weighted_hot_cells(x: torch.Tensor, cells: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The lower cell ``⌊x⌋`` and ``frac(x)`` of each value of a weighted-hot code of ``cells`` cells
    (docs/model.md §6.1; values are clipped into ``[0, cells − 1]``, so the top cell is one-hot)."""
    x = x.clamp(0.0, cells - 1.0)
    low = torch.floor(x).clamp(max=cells - 2).long() if cells > 1 else torch.zeros_like(x, dtype=torch.long)
    return low, x - low


class WeightedHot(nn.Module):
    """``nn.Linear(cells, out, bias=False)`` applied to the weighted-hot code ``h(x)`` of every value of ``x``:
    ``(1 − frac)·W[⌊x⌋] + frac·W[⌊x⌋ + 1]``, shape ``x.shape + (out,)``. ``cells`` must be at least 2."""

    def __init__(self, cells: int, out: int, gain: float = 1.0) -> None:
        super().__init__()
        self.cells = cells
        self.table = nn.Parameter(torch.empty(cells, out))
        nn.init.normal_(self.table, std=gain / math.sqrt(out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        low, frac = weighted_hot_cells(x, self.cells)
        frac = frac.to(self.table.dtype).unsqueeze(-1)
        below = self.table[low]
        return below + frac * (self.table[low + 1] - below)

    def extra_repr(self) -> str:
        return f"cells={self.cells}, out={self.table.shape[1]}"


def pool(x: torch.Tensor, mask: torch.Tensor | None, dim: int) -> torch.Tensor:
    """A permutation-invariant summary of a set along ``dim``: its mean and its maximum, concatenated on the last
    axis (Deep Sets; the mean carries fractions, which extrapolate across set sizes, the maximum "is there any").
    ``mask`` (``x.shape[:-1]``, bool) marks the members; an empty set pools to zeros."""
    if mask is None:
        size = x.shape[dim]
        if size <= 8:  # a few members (adversaries): pairwise maxima are far cheaper than amax and its backward
            members = x.unbind(dim)
            peak = members[0]
            for member in members[1:]:
                peak = torch.maximum(peak, member)
            return torch.cat([x.mean(dim=dim), peak], dim=-1)
        return torch.cat([x.mean(dim=dim), x.amax(dim=dim)], dim=-1)
    weight = mask.unsqueeze(-1).to(x.dtype)
    count = weight.sum(dim=dim).clamp_min(1.0)
    mean = (x * weight).sum(dim=dim) / count
    low = torch.finfo(x.dtype).min
    peak = torch.where(mask.unsqueeze(-1), x, torch.full_like(x, low)).amax(dim=dim)
    peak = torch.where(mask.any(dim=dim).unsqueeze(-1), peak, torch.zeros_like(peak))
    return torch.cat([mean, peak], dim=-1)
