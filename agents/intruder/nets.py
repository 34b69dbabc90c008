"""The dissertation's small networks (section 6.4: one hidden layer of 5, trained for 10000 epochs).

The intruder agent fits its three models in closed form by default; this is the dissertation's way, a
one-hidden-layer perceptron (sigmoid hidden units, softmax output, cross-entropy) trained by
full-batch gradient descent, kept to measure what the closed form buys. Written in numpy
rather than torch because the nets are 3-5-3: a torch step costs more than the arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Mlp:
    """Weights of ``softmax(sigmoid(x w1 + b1) w2 + b2)``."""

    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return _forward(self, x)[1]


def _forward(net: Mlp, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h = 1 / (1 + np.exp(-(x @ net.w1 + net.b1)))
    z = h @ net.w2 + net.b2
    z = np.exp(z - z.max(axis=1, keepdims=True))
    return h, z / z.sum(axis=1, keepdims=True)


def train_mlp(x: np.ndarray, y: np.ndarray, hidden: int, epochs: int, lr: float, rng: np.random.Generator) -> Mlp:
    """Fit inputs ``x`` ``(n, d)`` to target distributions ``y`` ``(n, k)``."""
    d, k = x.shape[1], y.shape[1]
    net = Mlp(rng.normal(0, 0.5, (d, hidden)), np.zeros(hidden), rng.normal(0, 0.5, (hidden, k)), np.zeros(k))
    w1, b1, w2, b2 = (a.copy() for a in (net.w1, net.b1, net.w2, net.b2))
    n = len(x)
    for _ in range(epochs):
        h = 1 / (1 + np.exp(-(x @ w1 + b1)))
        z = h @ w2 + b2
        p = np.exp(z - z.max(axis=1, keepdims=True))
        p /= p.sum(axis=1, keepdims=True)
        dz = (p - y) / n
        dh = (dz @ w2.T) * h * (1 - h)
        w2 -= lr * h.T @ dz
        b2 -= lr * dz.sum(axis=0)
        w1 -= lr * x.T @ dh
        b1 -= lr * dh.sum(axis=0)
    return Mlp(w1, b1, w2, b2)
