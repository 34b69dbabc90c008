"""A vectorised Mamdani fuzzy classifier: fuzzy inputs, if-then rules, a centroid output.

Written here rather than taken from scikit-fuzzy: its control API evaluates one input at a
time through a graph of Python objects, while the bank needs every model at every sample of
a batch in one numpy pass (and it would be a dependency for ~80 lines).

Inference: each rule's strength is the min (AND) or max (OR) of its antecedents' memberships
(a negated antecedent counts ``1 - mu``); a rule clips its consequent set at its strength
(min implication); the clipped sets are merged by max and defuzzified by centroid.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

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
        self._rules_of = [np.array([r.consequent == t for r in self.rules]) for t in terms]
        self._sets = np.stack([trapezoid(self.universe, *self.output[t]) for t in terms])  # (T, U)

    def strengths(self, **values: np.ndarray) -> np.ndarray:
        """Firing strength of every rule, shape ``(..., R)``."""
        missing = set(self.inputs) - set(values)
        if missing:
            raise ValueError(f"missing fuzzy inputs {sorted(missing)}")
        mu = {(v, t): trapezoid(values[v], *p) for v, terms in self.inputs.items() for t, p in terms.items()}
        out = []
        for r in self.rules:
            parts = [1.0 - mu[(v, t)] if neg else mu[(v, t)] for v, t, neg in r.antecedents]
            out.append(np.minimum.reduce(parts) if r.combine == "and" else np.maximum.reduce(parts))
        return np.stack(out, axis=-1)

    def infer(self, **values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Defuzzified output (centroid, ``(...)``) and the rule strengths (``(..., R)``)."""
        w = self.strengths(**values)
        per_term = np.stack([w[..., rules].max(axis=-1) for rules in self._rules_of], axis=-1)  # (..., T)
        merged = np.minimum(per_term[..., None], self._sets).max(axis=-2)  # (..., U)
        area = merged.sum(axis=-1)
        centroid = (merged @ self.universe) / np.where(area > 0, area, 1.0)
        return np.where(area > 0, centroid, 0.0), w
