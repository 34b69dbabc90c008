"""A vectorised Mamdani fuzzy classifier: fuzzy inputs, if-then rules, a centroid output.

Written here rather than taken from scikit-fuzzy: its control API evaluates one input at a
time through a graph of Python objects, while the bank needs every model at every sample of
a batch in one numpy pass (and it would be a dependency for ~80 lines).

Inference: each rule's strength is the min (AND) or max (OR) of its antecedents' memberships
(a negated antecedent counts ``1 - mu``); a rule clips its consequent set at its strength
(min implication); the clipped sets are merged by max and defuzzified by centroid. ``infer`` is
one compiled loop over the inputs (numba): in numpy the clipped sets are ``(..., terms,
resolution)`` temporaries, and the bank's diagnosis spent a fifth of its time there (1 ms a
block of 128 decisions of a unit, measured; compiled: ~0.05 ms).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numba
import numpy as np

INF = float("inf")


def trapezoid(x: np.ndarray, a: float, b: float, c: float, d: float) -> np.ndarray:
    """Membership rising from ``a`` to 1 at ``b``, 1 until ``c``, falling to 0 at ``d``
    (``a == b == -inf`` or ``c == d == inf`` give open shoulders)."""
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        rise = np.ones_like(x) if b == -INF else np.clip((x - a) / (b - a) if b > a else (x >= b) * 1.0, 0, 1)
        fall = np.ones_like(x) if c == INF else np.clip((d - x) / (d - c) if d > c else (x <= c) * 1.0, 0, 1)
    return np.minimum(rise, fall)


@dataclass(frozen=True)
class Rule:
    """``IF a is A AND/OR b is not B ... THEN output is term``."""

    antecedents: tuple[tuple[str, str, bool], ...]  # (variable, term, negated)
    consequent: str
    combine: str = "and"

    def __str__(self) -> str:
        parts = [f"{v} is {'not ' if neg else ''}{t}" for v, t, neg in self.antecedents]
        return f"IF {f' {self.combine.upper()} '.join(parts)} THEN likelihood is {self.consequent}"


def rule(text: str) -> Rule:
    """Parse ``"residual small and nearest near -> high"`` (``not`` negates a term)."""
    head, sep, consequent = text.partition("->")
    if not sep:
        raise ValueError(f"rule {text!r} needs '-> term'")
    words = head.split()
    combine = "or" if "or" in words else "and"
    antecedents, i = [], 0
    while i < len(words):
        if words[i] in ("and", "or"):
            i += 1
            continue
        negated = words[i + 1] == "not"
        term = words[i + 2] if negated else words[i + 1]
        antecedents.append((words[i], term, negated))
        i += 3 if negated else 2
    return Rule(tuple(antecedents), consequent.strip(), combine)


class Mamdani:
    """Inputs with named trapezoidal terms, rules, and an output on ``[0, 1]``."""

    def __init__(
        self,
        inputs: Mapping[str, Mapping[str, tuple[float, float, float, float]]],
        output: Mapping[str, tuple[float, float, float, float]],
        rules: Sequence[Rule | str],
        resolution: int = 101,
    ):
        self.inputs = {k: dict(v) for k, v in inputs.items()}
        self.output = dict(output)
        self.rules = [r if isinstance(r, Rule) else rule(r) for r in rules]
        for r in self.rules:
            for var, term, _ in r.antecedents:
                if var not in self.inputs or term not in self.inputs[var]:
                    raise ValueError(f"rule {r}: unknown input term {var}.{term}")
            if r.consequent not in self.output:
                raise ValueError(f"rule {r}: unknown output term {r.consequent!r}; allowed: {', '.join(self.output)}")
        self.universe = np.linspace(0.0, 1.0, resolution)
        # Rules with one consequent clip one set: their max strength clips it the same, so the
        # sets are merged per consequent term, not per rule (fewer (..., U) arrays; equal).
        terms = list(dict.fromkeys(r.consequent for r in self.rules))
        self._sets = np.stack([trapezoid(self.universe, *self.output[t]) for t in terms])  # (T, U)
        # The rules as arrays for the compiled _infer: per input term (variable, a, b, c, d); per
        # rule its antecedents' term indices (-1 after the last) and negations, OR or AND, and
        # its consequent's merged set.
        index, params = {}, []
        for v, (name, named) in enumerate(self.inputs.items()):
            for term, abcd in named.items():
                index[name, term] = len(params)
                params.append((v, *abcd))
        width = max(len(r.antecedents) for r in self.rules)
        ante, negated = np.full((len(self.rules), width), -1, np.int64), np.zeros((len(self.rules), width), np.bool_)
        for i, r in enumerate(self.rules):
            for j, (v, t, neg) in enumerate(r.antecedents):
                ante[i, j], negated[i, j] = index[v, t], neg
        either = np.array([r.combine == "or" for r in self.rules])
        term_of = np.array([terms.index(r.consequent) for r in self.rules], np.int64)
        self._arrays = (np.array(params, np.float64), ante, negated, either, term_of, self._sets)

    def _check(self, values: Mapping[str, np.ndarray]) -> None:
        missing = set(self.inputs) - set(values)
        if missing:
            raise ValueError(f"missing fuzzy inputs {sorted(missing)}")

    def strengths(self, **values: np.ndarray) -> np.ndarray:
        """Firing strength of every rule, shape ``(..., R)`` (what :meth:`infer` computes too)."""
        self._check(values)
        mu = {(v, t): trapezoid(values[v], *p) for v, terms in self.inputs.items() for t, p in terms.items()}
        out = []
        for r in self.rules:
            parts = [1.0 - mu[(v, t)] if neg else mu[(v, t)] for v, t, neg in r.antecedents]
            out.append(np.minimum.reduce(parts) if r.combine == "and" else np.maximum.reduce(parts))
        return np.stack(out, axis=-1)

    def infer(self, **values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Defuzzified output (centroid, ``(...)``) and the rule strengths (``(..., R)``)."""
        self._check(values)
        arrays = np.broadcast_arrays(*(np.asarray(values[v], dtype=np.float64) for v in self.inputs))
        shape = arrays[0].shape
        flat = np.stack([a.reshape(-1) for a in arrays])  # (V, N)
        out, w = np.empty(flat.shape[1]), np.empty((flat.shape[1], len(self.rules)))
        _infer(flat, *self._arrays, self.universe, out, w)
        return out.reshape(shape), w.reshape(*shape, len(self.rules))


@numba.njit(cache=True)
def _trapezoid(x: float, a: float, b: float, c: float, d: float) -> float:
    """:func:`trapezoid` of one value."""
    rise = 1.0 if b == -INF else (min(max((x - a) / (b - a), 0.0), 1.0) if b > a else (1.0 if x >= b else 0.0))
    fall = 1.0 if c == INF else (min(max((d - x) / (d - c), 0.0), 1.0) if d > c else (1.0 if x <= c else 0.0))
    return min(rise, fall)


@numba.njit(cache=True)
def _infer(
    values: np.ndarray,
    params: np.ndarray,
    ante: np.ndarray,
    negated: np.ndarray,
    either: np.ndarray,
    term_of: np.ndarray,
    sets: np.ndarray,
    universe: np.ndarray,
    out: np.ndarray,
    w: np.ndarray,
) -> None:
    """Per column of ``values (V, N)``: the rules' strengths into ``w (N, R)``, the centroid of
    the merged clipped sets into ``out (N,)``."""
    n_terms, (n_rules, width), (n_sets, n_u) = len(params), ante.shape, sets.shape
    mu, per_set = np.empty(n_terms), np.empty(n_sets)
    for n in range(values.shape[1]):
        for k in range(n_terms):
            mu[k] = _trapezoid(values[int(params[k, 0]), n], params[k, 1], params[k, 2], params[k, 3], params[k, 4])
        per_set[:] = 0.0
        for r in range(n_rules):
            s = 0.0 if either[r] else 1.0
            for j in range(width):
                k = ante[r, j]
                if k < 0:
                    break
                m = 1.0 - mu[k] if negated[r, j] else mu[k]
                s = max(s, m) if either[r] else min(s, m)
            w[n, r] = s
            per_set[term_of[r]] = max(per_set[term_of[r]], s)
        area = moment = 0.0
        for u in range(n_u):
            m = 0.0
            for t in range(n_sets):
                m = max(m, min(per_set[t], sets[t, u]))
            area += m
            moment += m * universe[u]
        out[n] = moment / area if area > 0 else 0.0
