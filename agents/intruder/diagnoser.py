"""``intruder``: the dissertation's intruder-game agent (chapter 6), with the fixes it proposed.

Per view (see :mod:`agents.intruder.vision`): segmentation with thresholds from the ambient
light, blobs, then per region a colour class and a pattern class from Gaussian classifiers
(quadratic discriminants) trained on rendered walls: colour on the white-balanced
chromaticity, pattern on two rotation-invariant shape measures (no network needed: on
rendered walls in every light, square and circle lie more than 8 standard deviations apart in
roundness, triangle and square more than 5 in each measure; see the tests).

On the learn view the dissertation's three models are fitted (section 6.3, figure 6.1):
``M1`` position -> colour, ``M2`` colour -> pattern, ``M3`` position -> pattern, with "empty"
a class of colour and pattern. Each is a softmax classifier of a one-hot input; its
maximum-likelihood weights are the log conditional frequencies of the learn view, so they are
set in closed form (additive smoothing ``alpha`` as the prior) rather than by the dissertation's 10000
epochs of back-propagation, which is where its modelling-error false positives came from.

On the detect view, per position, the learnt wall is predicted as ``M1(c | p) * (M3(s | p) +
M2(s | c)) / 2``: the two pattern models are the redundant pair. With the classifiers'
posteriors over what is seen, this gives a probability of every label (the rule of the env:
added, removed, colour mismatch, else pattern mismatch, else no change); the label is the most
probable one and the probability is :meth:`confidence`. Where the colour -> pattern relation of
the learn wall is ambiguous (red seen both round and square), M2 and M3 disagree and the
confidence drops; where the three agree it is near 1: the redundancy as confidence the dissertation
proposed but did not build.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.base import TRAIN_SEED_BASE, BaseDiagnoser, Budget, EnvMaker
from agents.intruder.nets import train_mlp
from agents.intruder.vision import Blobs, read_symbolic, see


def fit_gaussians(x: np.ndarray, y: np.ndarray, n: int, ridge: float) -> tuple[np.ndarray, np.ndarray]:
    """Per class mean ``(n, d)`` and inverse covariance ``(n, d, d)`` (ridge-regularised)."""
    d = x.shape[1]
    means, precisions = np.zeros((n, d)), np.zeros((n, d, d))
    for k in range(n):
        xk = x[y == k]
        if len(xk) < 2:
            raise ValueError(f"class {k} has {len(xk)} training samples; train on more games")
        means[k] = xk.mean(axis=0)
        precisions[k] = np.linalg.inv(np.cov(xk.T).reshape(d, d) + ridge * np.eye(d))
    return means, precisions


def gaussian_posterior(x: np.ndarray, means: np.ndarray, precisions: np.ndarray) -> np.ndarray:
    """Class posteriors ``(..., n)`` under equal priors."""
    diff = x[..., None, :] - means
    maha = np.einsum("...kd,kde,...ke->...k", diff, precisions, diff)
    logdet = np.linalg.slogdet(precisions)[1]
    log_p = -0.5 * maha + 0.5 * logdet
    log_p -= log_p.max(axis=-1, keepdims=True)
    p = np.exp(log_p)
    return p / p.sum(axis=-1, keepdims=True)


class IntruderDiagnoser(BaseDiagnoser):
    """The intruder-game agent for ``fdd_envs/IntruderWall-v0`` (rgb or symbolic observations).

    Args:
        alpha: additive smoothing of the three models (a count added to every class).
        presence: probability that a region with a blob holds an object (and without one,
            is empty): the segmentation's reliability.
        floor: segmentation threshold floor (chromaticity); see :func:`see`.
        k: noise multiple of the ambient-adaptive threshold.
        min_area: smallest blob (px).
        train_games: rendered walls the classifiers are trained on (``budget.episodes`` wins).
        segmentation: ``"ambient"`` (thresholds from the observed light) or ``"fixed"`` (the
            seed's fixed colour ranges: the wall as in normal light, a fixed threshold), to
            measure what the ambient thresholds buy.
        models: ``"exact"`` (closed form) or ``"mlp"``: the dissertation's networks.
        epochs: full-batch steps of the ``"mlp"`` networks on the learn view.
        hidden: their sigmoid units.
    """

    name = "intruder"

    def __init__(
        self,
        alpha: float = 0.01,
        presence: float = 0.99,
        floor: float = 0.06,
        k: float = 8.0,
        min_area: int = 20,
        train_games: int = 200,
        segmentation: str = "ambient",
        models: str = "exact",
        epochs: int = 10000,
        hidden: int = 5,
    ):
        super().__init__(
            alpha=alpha,
            presence=presence,
            floor=floor,
            k=k,
            min_area=min_area,
            train_games=train_games,
            segmentation=segmentation,
            models=models,
            epochs=epochs,
            hidden=hidden,
        )
        self.check_float_params({"alpha": (0, None), "presence": (0, 1), "floor": (None, None), "k": (None, None)})
        self.check_int_params({"min_area": 0, "train_games": 1, "epochs": 1, "hidden": 1})
        if models not in ("exact", "mlp"):
            raise ValueError(f"models must be 'exact' or 'mlp', got {models!r}")
        if int(epochs) < 1 or int(hidden) < 1:
            raise ValueError(f"epochs and hidden must be >= 1, got epochs={epochs}, hidden={hidden}")
        self.models, self.epochs, self.hidden = models, int(epochs), int(hidden)
        if segmentation not in ("ambient", "fixed"):
            raise ValueError(f"segmentation must be 'ambient' or 'fixed', got {segmentation!r}")
        self.segmentation = segmentation
        self.fixed_wall: np.ndarray | None = None  # "fixed": the wall's DN in normal light (set by train)
        self.alpha, self.presence = float(alpha), float(presence)
        self.floor, self.k, self.min_area, self.train_games = float(floor), float(k), int(min_area), int(train_games)
        if not 0 < self.presence < 1 or self.alpha <= 0:
            raise ValueError(f"presence must be in (0, 1) and alpha > 0, got presence={presence}, alpha={alpha}")
        self.colour_model: tuple[np.ndarray, np.ndarray] | None = None
        self.pattern_model: tuple[np.ndarray, np.ndarray] | None = None
        self._rule: np.ndarray | None = None
        self.reset()

    # -- training ------------------------------------------------------------------------
    def train(self, make: EnvMaker, budget: Budget) -> None:
        """Fit the colour and pattern classifiers on learn views of rendered walls.

        The walls are drawn under every light condition (``"fixed"``: in normal light, where the
        seed set its ranges, and the wall's median colour there becomes the fixed reference);
        their object names (``info["wall"]``) are the training labels.
        """
        if self._schema().name != "IntruderWall":
            raise ValueError(f"the intruder diagnoser plays fdd_envs/IntruderWall-v0 only, not {self._schema().name}")
        fixed = self.segmentation == "fixed"
        env = make(light="normal" if fixed else "random", p_occupied=1.0)
        try:
            if fixed:
                views = [env.reset(seed=TRAIN_SEED_BASE - 1 - g)[0] for g in range(10)]
                self.fixed_wall = np.median(np.stack(views).reshape(-1, 3), axis=0).astype(np.float32)
            cfg = env.unwrapped.config
            self.colours, self.patterns = tuple(cfg["colours"]), tuple(cfg["patterns"])
            games = budget.episodes or self.train_games
            x, colour, pattern = [], [], []
            for g in range(games):
                obs, info = env.reset(seed=TRAIN_SEED_BASE + g)
                blobs = self._see(obs)
                for p, name in enumerate(info["wall"]):
                    if name != "empty" and blobs.present[p]:
                        c, s = name.split()
                        x.append(blobs.features[p])
                        colour.append(self.colours.index(c))
                        pattern.append(self.patterns.index(s))
        finally:
            env.close()
        x, colour, pattern = np.array(x), np.array(colour), np.array(pattern)
        self.colour_model = fit_gaussians(x[:, :2], colour, len(self.colours), 1e-4)
        self.pattern_model = fit_gaussians(x[:, 2:], pattern, len(self.patterns), 1e-5)
        self._build_rule()

    def _build_rule(self) -> None:
        """``rule[c, s, c', s']``: the label of learnt (c, s) seen as (c', s'); index 0 is empty."""
        nc, ns = len(self.colours) + 1, len(self.patterns) + 1
        rule = np.zeros((nc, ns, nc, ns), np.int64)
        for c in range(nc):
            for s in range(ns):
                for c2 in range(nc):
                    for s2 in range(ns):
                        was, now = c > 0, c2 > 0  # M1 (position -> colour) knows "empty"
                        if not was and now:
                            rule[c, s, c2, s2] = 3
                        elif was and not now:
                            rule[c, s, c2, s2] = 4
                        elif was and now:
                            rule[c, s, c2, s2] = 1 if c != c2 else (2 if s != s2 else 0)
        self._rule = rule

    # -- playing -------------------------------------------------------------------------
    def reset(self) -> None:
        super().reset()
        self._views = 0
        self._m1 = self._m2 = self._m3 = None
        self._probs: np.ndarray | None = None
        self._seen: np.ndarray | None = None  # the last view's posterior (see observe)

    def _see(self, obs: np.ndarray) -> Blobs:
        positions = len(self._schema().components)
        if obs.ndim == 3:
            return see(obs, positions, self.floor, self.k, self.min_area, self.fixed_wall)
        return read_symbolic(obs, positions)

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """Per position the posterior over what is there, ``(P, 1 + colours, 1 + patterns)``:
        ``[p, 0, 0]`` empty, ``[p, c, s]`` colour ``c - 1`` with pattern ``s - 1``."""
        if self.colour_model is None:
            raise RuntimeError("IntruderDiagnoser must be fit(env) before use")
        blobs = self._see(obs)
        pc = gaussian_posterior(blobs.features[:, :2], *self.colour_model)
        ps = gaussian_posterior(blobs.features[:, 2:], *self.pattern_model)
        full = np.where(blobs.present, self.presence, 1 - self.presence)
        q = np.zeros((len(full), pc.shape[1] + 1, ps.shape[1] + 1))
        q[:, 0, 0] = 1 - full
        q[:, 1:, 1:] = full[:, None, None] * pc[:, :, None] * ps[:, None, :]
        return q

    def learn(self, q: np.ndarray) -> None:
        """Fit M1 (position -> colour), M2 (colour -> pattern), M3 (position -> pattern)."""
        a = self.alpha
        colour, pattern = q.sum(axis=2), q.sum(axis=1)
        self._m1 = (colour + a) / (1 + a * colour.shape[1])
        self._m3 = (pattern + a) / (1 + a * pattern.shape[1])
        counts = q.sum(axis=0)  # expected (colour, pattern) co-occurrences on the wall
        self._m2 = (counts + a) / (counts.sum(axis=1, keepdims=True) + a * pattern.shape[1])
        if self.models == "mlp":  # the dissertation's way: the same three maps, back-propagated
            rng = np.random.default_rng(0)
            P, nc = colour.shape
            fit = lambda x, y: train_mlp(x, y, self.hidden, self.epochs, 0.5, rng)  # noqa: E731
            self._m1 = fit(np.eye(P), colour)(np.eye(P))
            self._m3 = fit(np.eye(P), pattern)(np.eye(P))
            self._m2 = fit(colour, pattern)(np.eye(nc))

    def label_probabilities(self, q: np.ndarray) -> np.ndarray:
        """``(P, 6)`` probability of each label per position (the last, unknown, is 0)."""
        learnt = self._m1[:, :, None] * (self._m3[:, None, :] + self._m2[None, :, :]) / 2
        joint = learnt[:, :, :, None, None] * q[:, None, None, :, :]
        probs = np.zeros((q.shape[0], 6))
        for label in range(5):
            probs[:, label] = joint[:, self._rule == label].sum(axis=1)
        return probs / probs.sum(axis=1, keepdims=True)

    def predict(self, obs: np.ndarray) -> np.ndarray:
        P = len(self._schema().components)
        if self._views == 0:
            self._seen = self.observe(obs)
            self.learn(self._seen)
            labels = np.zeros(P, np.int64)
            self._probs = np.eye(6)[labels]
        elif self._views == 1:
            self._seen = self.observe(obs)
            self._probs = self.label_probabilities(self._seen)
            labels = self._probs.argmax(axis=1)
        else:  # the env re-shows the detect view after the game: keep the diagnosis
            labels = self.last_labels
        self._views += 1
        self.last_labels = labels
        return labels

    def confidence(self) -> list[np.ndarray]:
        if self._probs is None:
            raise RuntimeError("confidence() needs a prediction first")
        n = self._schema().n_labels
        return [row[:k] for row, k in zip(self._probs, n, strict=True)]

    def explain(self) -> str:
        if self._seen is None or self.last_labels is None:
            return ""
        modes = self._schema().components[0].labels
        names = ("empty", *self.colours), ("empty", *self.patterns)
        parts = []
        for p, label in enumerate(self.last_labels):
            c, s = np.unravel_index(int(self._seen[p].argmax()), self._seen[p].shape)
            parts.append(f"pos{p + 1}: sees {names[0][c]} {names[1][s]}, {modes[label]} ({self._probs[p, label]:.2f})")
        return "; ".join(parts)

    # -- persistence ---------------------------------------------------------------------
    def get_state(self) -> dict[str, np.ndarray]:
        if self.colour_model is None:
            return {}
        return {
            "colour_means": self.colour_model[0],
            "colour_precisions": self.colour_model[1],
            "pattern_means": self.pattern_model[0],
            "pattern_precisions": self.pattern_model[1],
            "colours": np.array(self.colours),
            "patterns": np.array(self.patterns),
            **({} if self.fixed_wall is None else {"fixed_wall": self.fixed_wall}),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        if not state:
            return
        self.colour_model = (state["colour_means"], state["colour_precisions"])
        self.pattern_model = (state["pattern_means"], state["pattern_precisions"])
        self.colours = tuple(str(c) for c in state["colours"])
        self.patterns = tuple(str(p) for p in state["patterns"])
        self.fixed_wall = state.get("fixed_wall")
        self._build_rule()
