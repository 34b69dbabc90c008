"""Batched time-delay networks: many small models trained at once in one torch module.

A :class:`BatchedTDNN` holds ``M`` independent networks with a leading model dimension (one
``einsum`` evaluates them all). Each maps a row of tapped signals (:func:`tapped`) to the
outputs: a linear part plus a tanh hidden layer,
``y = phi W + b + tanh(phi W1 + b1) W2``. The linear part is solved first by least squares
(so a linear plant is modelled exactly) and the whole net is then refined with Adam, full
batch: a bank of a dozen models trains in about a second on a CPU.

Inputs of different models may have different widths: rows are zero-padded to the widest
model and the unused outputs masked out of the loss.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

# Small batched matmuls: one thread is fastest. Measured on the shared 2-core machine, one
# forward+backward of 6 models x 4000 rows: 1.1-1.3 ms on 1 thread, 12-40 ms on 2 (contention).
torch.set_num_threads(1)
DTYPE = torch.float32  # bmm in float32 is ~8x faster than float64 here; residuals need ~1e-5


def tapped(
    signals: np.ndarray, inputs: np.ndarray, outputs: np.ndarray, in_lags: Sequence[int], out_lags: Sequence[int]
) -> np.ndarray:
    """Rows ``[x[t - i] for i in in_lags] + [y[t - j] for j in out_lags]`` of ``signals[..., t, :]``.

    Args:
        signals: ``(..., T, S)`` measured signals.
        inputs, outputs: column indices of the input and the output signals.
        in_lags, out_lags: the taps (lag 0 of an input is allowed: it is measured at t; an
            output's own lag 0 is what is predicted, so output lags start at 1 or later).

    Returns:
        ``(..., T, F)`` with ``F = len(in_lags) * len(inputs) + len(out_lags) * len(outputs)``;
        NaN where a tap reaches before the first sample.
    """
    T = signals.shape[-2]
    cols = []
    for idx, lags in ((inputs, in_lags), (outputs, out_lags)):
        for lag in lags:
            block = np.full((*signals.shape[:-2], T, len(idx)), np.nan)
            if lag < T:
                block[..., lag:, :] = signals[..., : T - lag, idx]
            cols.append(block)
    return np.concatenate(cols, axis=-1)


class BatchedTDNN(nn.Module):
    """``M`` networks of ``F`` padded inputs, ``H`` tanh hidden units and ``O`` padded outputs."""

    def __init__(self, n_models: int, n_features: int, n_hidden: int, n_outputs: int, seed: int = 0):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        M, F, H, n_out = n_models, n_features, n_hidden, n_outputs
        self.lin_w = nn.Parameter(torch.zeros(M, F, n_out, dtype=DTYPE))
        self.lin_b = nn.Parameter(torch.zeros(M, 1, n_out, dtype=DTYPE))
        self.w1 = nn.Parameter(torch.randn(M, F, H, generator=g, dtype=DTYPE) / max(F, 1) ** 0.5)
        self.b1 = nn.Parameter(torch.zeros(M, 1, H, dtype=DTYPE))
        self.w2 = nn.Parameter(torch.zeros(M, H, n_out, dtype=DTYPE))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x``: ``(M, N, F)`` -> ``(M, N, O)``."""
        hidden = torch.tanh(torch.baddbmm(self.b1, x, self.w1))
        return torch.baddbmm(self.lin_b, x, self.lin_w) + torch.bmm(hidden, self.w2)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Numpy in and out, no gradient: ``(M, N, F)`` -> ``(M, N, O)``."""
        with torch.no_grad():
            return self(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))).numpy().astype(np.float64)

    def arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The state dict as plain arrays (for ``state.npz``)."""
        return {prefix + k: v.detach().numpy().copy() for k, v in self.state_dict().items()}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], prefix: str = "") -> BatchedTDNN:
        """Inverse of :meth:`arrays`; the shapes give the sizes."""
        M, F, H = arrays[prefix + "w1"].shape
        net = cls(M, F, H, arrays[prefix + "w2"].shape[2])
        net.load_state_dict({k: torch.from_numpy(arrays[prefix + k]) for k in net.state_dict()})
        return net


def fit_linear(net: BatchedTDNN, x: torch.Tensor, y: torch.Tensor, ridge: float = 1e-6) -> None:
    """Set the linear part to the ridge least-squares fit of ``y`` on ``x`` (all models at once)."""
    M, N, F = x.shape
    a = torch.cat([x.double(), torch.ones(M, N, 1, dtype=torch.float64)], dim=2)
    gram = a.transpose(1, 2) @ a / N + ridge * torch.eye(F + 1, dtype=torch.float64)
    theta = torch.linalg.solve(gram, a.transpose(1, 2) @ y.double() / N).to(DTYPE)
    with torch.no_grad():
        net.lin_w.copy_(theta[:, :F])
        net.lin_b.copy_(theta[:, F:])


def train_bank(
    net: BatchedTDNN,
    x: np.ndarray,
    y: np.ndarray,
    mask: np.ndarray,
    epochs: int = 300,
    lr: float = 3e-3,
) -> np.ndarray:
    """Least squares for the linear part, then full-batch Adam on everything.

    Args:
        x: ``(M, N, F)`` features (already scaled, padded with zeros); trained in float32.
        y: ``(M, N, O)`` targets (padded with zeros).
        mask: ``(M, O)`` 1 for a real output, 0 for padding.

    Returns:
        The mean-squared error per model after training, ``(M,)``.
    """
    xt, yt = torch.from_numpy(x.astype(np.float32)), torch.from_numpy(y.astype(np.float32))
    w = torch.from_numpy(mask.astype(np.float32))[:, None, :]
    fit_linear(net, xt, yt)
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    for _ in range(epochs):
        optimiser.zero_grad()
        loss = (((net(xt) - yt) ** 2) * w).sum() / w.sum() / xt.shape[1]
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        mse = (((net(xt) - yt) ** 2) * w).sum(dim=(1, 2)) / w.sum(dim=(1, 2)) / xt.shape[1]
    return mse.numpy()
