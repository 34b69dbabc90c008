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

import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
import torch
from numpy.lib.stride_tricks import sliding_window_view
from torch import nn

# Small batched matmuls: one thread is fastest (more threads spend the time contending, and a
# sweep runs one process per core anyway).
torch.set_num_threads(1)
DTYPE = torch.float32  # the residuals need ~1e-5 relative; float64 bmm would cost several times more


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
    groups = [(np.asarray(idx), list(lags)) for idx, lags in ((inputs, in_lags), (outputs, out_lags)) if len(lags)]
    out = np.full((*signals.shape[:-2], T, sum(len(idx) * len(lags) for idx, lags in groups)), np.nan, signals.dtype)
    col = 0
    for idx, lags in groups:
        width = len(idx) * len(lags)
        hi = max(lags)
        if hi < T:
            # One strided view of all the taps, copied once (lag-major columns, as documented).
            window = sliding_window_view(signals[..., idx], hi + 1, axis=-2)[..., hi - np.asarray(lags)]
            out[..., hi:, col : col + width] = np.swapaxes(window, -1, -2).reshape(*window.shape[:-2], width)
        for k, lag in enumerate(lags):  # the first rows, where only the shorter taps reach
            stop = min(hi, T)
            if lag < stop:
                out[..., lag:stop, col + k * len(idx) : col + (k + 1) * len(idx)] = signals[..., : stop - lag, idx]
        col += width
    return out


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
        # The range of each output seen in training: predictions saturate there as the real
        # signals do (an amplifier at its rails), so no smooth model has to bend to fit a clip.
        self.register_buffer("y_lo", torch.full((M, 1, n_out), -torch.inf, dtype=DTYPE))
        self.register_buffer("y_hi", torch.full((M, 1, n_out), torch.inf, dtype=DTYPE))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x``: ``(M, N, F)`` -> ``(M, N, O)``."""
        hidden = torch.tanh(torch.baddbmm(self.b1, x, self.w1))
        out = torch.baddbmm(self.lin_b, x, self.lin_w) + torch.bmm(hidden, self.w2)
        return torch.minimum(torch.maximum(out, self.y_lo), self.y_hi)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Numpy in and out, no gradient: ``(M, N, F)`` -> ``(M, N, O)``."""
        with torch.no_grad():
            return self(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))).numpy().astype(np.float64)

    def predict_groups(self, xs: Sequence[np.ndarray], group: np.ndarray) -> np.ndarray:
        """Model m on the rows ``xs[group[m]] (N, F_g)``, ``F_g <= F`` (the first F_g padded
        inputs), all groups the same N: ``(M, N, O)``. The models of one unit share its
        features, never copied per model (a long episode's features times the models would
        be hundreds of MB)."""
        with torch.no_grad():
            out = torch.empty(len(group), len(xs[0]), self.lin_w.shape[2], dtype=DTYPE)
            for g, x in enumerate(xs):
                m = torch.from_numpy(np.flatnonzero(group == g))
                if not len(m):
                    continue
                xg, f = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)), x.shape[1]
                hidden = torch.tanh(torch.matmul(xg, self.w1[m, :f]) + self.b1[m])
                y = torch.matmul(xg, self.lin_w[m, :f]) + self.lin_b[m] + torch.bmm(hidden, self.w2[m])
                out[m] = torch.minimum(torch.maximum(y, self.y_lo[m]), self.y_hi[m])
            return out.numpy().astype(np.float64)

    def predict_linear_taps(
        self,
        signals: np.ndarray,
        models: np.ndarray,
        taps: Sequence[tuple[np.ndarray, Sequence[int]]],
    ) -> np.ndarray:
        """What :meth:`predict_groups` gives for the models ``models`` on :func:`tapped` rows of
        ``signals (T, S)`` with the column groups ``taps`` (signal indices, lags), for linear
        networks (no hidden units), without building the rows. ``(len(models), T, O)``, in
        float64; rows before the oldest tap are not filled (garbage); a missing (NaN) sample makes
        NaN the rows that tap it. A row sums its terms in an order that does not depend on the
        number of rows, so a step-by-step history predicts the bits an episode does (tested); a
        BLAS product would not (its blocking follows the number of rows)."""
        if self.w1.shape[2]:
            raise ValueError("predict_linear_taps is for networks without hidden units")
        plan = self._taps_plan(models, taps)
        out = _summed_taps(signals, plan)
        return np.minimum(np.maximum(out, plan.lo), plan.hi)

    def _taps_plan(self, models: np.ndarray, taps: Sequence[tuple[np.ndarray, Sequence[int]]]) -> TapsPlan:
        """The weights of ``models`` laid out for :func:`_summed_taps`, made once per set of
        models, taps and state of the parameters: a step-by-step run asks for them at every
        decision, and converting them from the tensors cost more than the sums."""
        key = (np.asarray(models).tobytes(), tuple((tuple(np.asarray(i).tolist()), tuple(lags)) for i, lags in taps))
        # In-place changes (training, a loaded state) bump a tensor's version; a new tensor has
        # another id or storage. A change through ``.data`` bumps neither (nothing here makes one).
        state = tuple((id(p), p.data_ptr(), p._version) for p in (self.lin_w, self.lin_b, self.y_lo, self.y_hi))
        plans = _PLANS.setdefault(self, {})
        if key in plans and plans[key][0] == state:
            return plans[key][1]
        with torch.no_grad():
            w = self.lin_w[models].double().numpy()  # (m, F, O)
            lo, hi = self.y_lo[models].double().numpy(), self.y_hi[models].double().numpy()
            bias = self.lin_b[models].double().numpy()  # (m, 1, O)
        signal = np.concatenate([np.tile(np.asarray(idx), len(lags)) for idx, lags in taps]).astype(np.int64)
        lag = np.concatenate([np.repeat(np.asarray(lags), len(idx)) for idx, lags in taps]).astype(np.int64)
        weights = np.ascontiguousarray(w[:, : len(signal)].transpose(1, 0, 2).reshape(len(signal), -1))  # (cols, m O)
        plan = TapsPlan(signal, lag, weights, bias.reshape(-1), lo, hi)
        plans[key] = (state, plan)
        return plan

    def arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The state dict as plain arrays (for ``state.npz``)."""
        return {prefix + k: v.detach().numpy().copy() for k, v in self.state_dict().items()}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], prefix: str = "") -> BatchedTDNN:
        """Inverse of :meth:`arrays`; the shapes give the sizes."""
        M, F, H = arrays[prefix + "w1"].shape
        net = cls(M, F, H, arrays[prefix + "w2"].shape[2])
        saved = {k: torch.from_numpy(arrays[prefix + k]) for k in net.state_dict() if prefix + k in arrays}
        net.load_state_dict({**net.state_dict(), **saved})  # files from before the output range: unclipped
        return net


def robust_lstsq(
    a: torch.Tensor,
    y: torch.Tensor,
    ridge: float = 1e-6,
    trim: float | None = None,
    rounds: int = 3,
    keep: torch.Tensor | None = None,
    start: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Ridge least squares of ``y (M, N, O)`` on ``a (M, N, P)`` per model, float64.

    With ``trim``, refit ``rounds`` times without the rows whose residual is over ``trim``
    robust standard deviations (1.4826 MAD): rows at a saturation (an amplifier at its rails)
    would otherwise tilt the fit of the linear range, where a fault must show. Returns the
    ``(M, P, O)`` coefficients and the ``(M, N)`` row weights used (1 kept, 0 trimmed);
    ``keep`` gives the rows that may be used (default: all), ``start`` those of the first
    fit (default: ``keep``): from a trusted subset, the rounds then admit the other rows the
    fit explains, where a regime the model cannot represent would tilt a fit of all rows (the
    robust sigma is over all rows: a regime of more than half of them widens it). A model with
    no ``start`` rows starts from all it may use.
    """
    a, y = a.double(), y.double()
    eye = torch.eye(a.shape[2], dtype=torch.float64)
    allowed = torch.ones(a.shape[:2], dtype=torch.float64) if keep is None else keep.double()
    keep = allowed if start is None else allowed * start.double()
    keep = torch.where((keep.sum(dim=1) > 0)[:, None], keep, allowed)
    for r in range(1 + (rounds if trim is not None else 0)):
        wa = a * keep[..., None]
        n = keep.sum(dim=1).clamp(min=1.0)[:, None, None]
        theta = torch.linalg.solve(wa.transpose(1, 2) @ a / n + ridge * eye, wa.transpose(1, 2) @ y / n)
        if trim is None or r == rounds:
            break
        resid = y - a @ theta
        centre = resid.median(dim=1, keepdim=True).values
        mad = (resid - centre).abs().median(dim=1, keepdim=True).values * 1.4826
        keep = allowed * (((resid - centre).abs() / mad.clamp(min=1e-12)).amax(dim=2) <= trim).double()
    return theta, keep


def _with_ones(*parts: torch.Tensor) -> torch.Tensor:
    ones = torch.ones(*parts[0].shape[:2], 1, dtype=parts[0].dtype)
    return torch.cat([*parts, ones], dim=2)


def fit_linear(
    net: BatchedTDNN,
    x: torch.Tensor,
    y: torch.Tensor,
    trim: float | None = None,
    keep: torch.Tensor | None = None,
    start: torch.Tensor | None = None,
) -> torch.Tensor:
    """Set the linear part to the (robust) least-squares fit of ``y`` on ``x``, all models at
    once (see :func:`robust_lstsq`); returns the rows it kept ``(M, N)``."""
    F = x.shape[2]
    theta, kept = robust_lstsq(_with_ones(x), y, trim=trim, keep=keep, start=start)
    with torch.no_grad():
        net.lin_w.copy_(theta[:, :F].to(DTYPE))
        net.lin_b.copy_(theta[:, F:].to(DTYPE))
    return kept


def refit_readout(
    net: BatchedTDNN,
    x: torch.Tensor,
    y: torch.Tensor,
    trim: float | None = None,
    keep: torch.Tensor | None = None,
    start: torch.Tensor | None = None,
) -> None:
    """Given the hidden units, solve the output layer (linear part, bias, ``w2``) by least
    squares: Adam leaves the weights jittering by about its learning rate, far coarser than
    the noise of an exact physical relation (an amplifier's output voltage)."""
    F, H = x.shape[2], net.w1.shape[2]
    with torch.no_grad():
        hidden = torch.tanh(torch.baddbmm(net.b1, x, net.w1))
        theta, _ = robust_lstsq(_with_ones(x, hidden), y, ridge=1e-9, trim=trim, keep=keep, start=start)
        net.lin_w.copy_(theta[:, :F].to(DTYPE))
        net.w2.copy_(theta[:, F : F + H].to(DTYPE))
        net.lin_b.copy_(theta[:, F + H :].to(DTYPE))


def train_bank(
    net: BatchedTDNN,
    x: np.ndarray,
    y: np.ndarray,
    mask: np.ndarray,
    epochs: int = 300,
    lr: float = 3e-3,
    trim: float | None = None,
    clip: bool = False,
    start: np.ndarray | None = None,
) -> np.ndarray:
    """Least squares for the linear part, full-batch Adam, least squares for the output layer.

    Args:
        x: ``(M, N, F)`` features (already scaled, padded with zeros); trained in float32.
        y: ``(M, N, O)`` targets (padded with zeros).
        mask: ``(M, O)`` 1 for a real output, 0 for padding.
        trim: robust linear fit (see :func:`fit_linear`); ``None``: plain least squares.
        clip: saturate each output at the range of its training targets.
        start: ``(M, N)`` rows the robust fit starts from (see :func:`robust_lstsq`); Adam
            then learns from the rows the linear fit kept.

    Returns:
        The mean-squared error per model after training, ``(M,)``.
    """
    xt, yt = torch.from_numpy(x.astype(np.float32)), torch.from_numpy(y.astype(np.float32))
    w = torch.from_numpy(mask.astype(np.float32))[:, None, :]
    keep = None
    if clip:
        with torch.no_grad():
            lo, hi = yt.amin(dim=1, keepdim=True), yt.amax(dim=1, keepdim=True)
            net.y_lo.copy_(lo)
            net.y_hi.copy_(hi)
            # Rows near the ends of the range are the saturation's (a rail plus its noise): the
            # clip explains them, not the fit.
            edge = 0.02 * (hi - lo)
            keep = ((yt > lo + edge) & (yt < hi - edge) | (w == 0)).all(dim=2).double()
    first = None if start is None else torch.from_numpy(np.asarray(start, dtype=np.float64))
    kept = fit_linear(net, xt, yt, trim=trim, keep=keep, start=first)
    rows = w.expand(-1, xt.shape[1], -1) if start is None else w * kept.float()[..., None]
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    for _ in range(epochs):
        optimiser.zero_grad()
        loss = (((net(xt) - yt) ** 2) * rows).sum() / rows.sum().clamp(min=1.0)
        loss.backward()
        optimiser.step()
    refit_readout(net, xt, yt, trim=trim, keep=keep, start=first)
    with torch.no_grad():
        mse = (((net(xt) - yt) ** 2) * w).sum(dim=(1, 2)) / w.sum(dim=(1, 2)) / xt.shape[1]
    return mse.numpy()


#: Samples per block of :func:`_tapped_sums`: a block of every output's rows stays in the cache
#: while the columns are added to it one by one.
TAP_BLOCK = 1024


@dataclass(frozen=True)
class TapsPlan:
    """Linear models' weights laid out for :func:`_summed_taps`: column ``c`` taps signal
    ``signal[c]`` at lag ``lag[c]`` with the weights ``weights[c]`` of every model and output
    (``m`` models of ``n_out`` outputs, flattened); ``bias`` likewise; ``lo``, ``hi`` the clip
    (whose shape gives ``m`` and ``n_out``)."""

    signal: np.ndarray
    lag: np.ndarray
    weights: np.ndarray  # (cols, m n_out)
    bias: np.ndarray  # (m n_out,)
    lo: np.ndarray  # (m, 1, n_out)
    hi: np.ndarray


#: Each network's plans (:meth:`BatchedTDNN._taps_plan`), outside the module so that they are
#: neither pickled nor saved with it, and go with it.
_PLANS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _summed_taps(signals: np.ndarray, plan: TapsPlan) -> np.ndarray:
    """The linear predictions ``(m, T, O)`` of ``plan``: every row summed from the samples it
    taps, column by column in a compiled loop."""
    out = np.empty((len(plan.bias), len(signals)))  # (m O, T): a row's samples side by side
    out[:] = plan.bias[:, None]
    x = np.ascontiguousarray(signals.T, dtype=np.float64)  # (S, T)
    _tapped_sums(x, plan.signal, plan.lag, plan.weights, int(plan.lag.max()), TAP_BLOCK, out)
    m, _, n_out = plan.lo.shape
    return out.reshape(m, n_out, len(signals)).transpose(0, 2, 1)


@numba.njit(cache=True)
def _tapped_sums(x, signal, lag, weights, oldest, block, out):  # pragma: no cover (compiled)
    """``out[n, t] += x[signal[c], t - lag[c]] * weights[c, n]`` for every ``t >= oldest``, the
    columns ``c`` in order: a row's sum never depends on how many rows there are, and over a
    block of rows the loop runs along contiguous samples (vectorised)."""
    T = x.shape[1]
    for start in range(oldest, T, block):
        stop = min(start + block, T)
        for n in range(weights.shape[1]):
            row = out[n]
            for c in range(len(signal)):
                w, xs = weights[c, n], x[signal[c]]
                # Unsigned offsets: no negative-index wraparound test in the loop, which kept
                # it from being vectorised (t - lag >= 0 from the oldest tap on).
                src, dst = np.uint64(start - lag[c]), np.uint64(start)
                for i in range(np.uint64(stop - start)):
                    row[dst + i] += xs[src + i] * w
