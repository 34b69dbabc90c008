"""The suite's score card: per fault mode and overall, from every episode's scores.

Definitions (on top of :mod:`benchmarks.metrics`, per episode and faulty component):

- detection rate: the share of episodes in which the component was labelled faulty (any
  label but healthy) at some sample of its fault window; isolation rate: labelled with the
  true mode at some sample of it; diagnostic accuracy: the mean over episodes of the share of
  the window labelled with the true mode, in %. *After the ramp*: an incipient fault scored
  only from the end of its rise (the other profiles as they are).
- delays count the misses: the share of episodes detected within ``h`` samples of the onset
  (a miss is never within), and the Kaplan-Meier median of the detection delay with a miss
  censored at its fault window's last sample (``None``: more than half missed).
- delay / oracle bound: the detection run length (``delay + 1``) over the oracle's
  (:func:`benchmarks.oracle.transient_run_length`) at the diagnoser's own false-alarm rate in
  the fault-free episodes (no false alarm seen: at an ARL0 of the samples watched, so the
  ratio is an upper bound, ``oracle_gamma_exact`` false); a miss is an infinite ratio (so the
  median is ``None`` when more than half are misses), a fault the oracle itself cannot detect
  in its window is left out.
- isolation bound (``fdd-bench suite --bound``): per single-fault episode, the most of its
  fault's samples (after the ramp, as ``accuracy_after_ramp``) that a diagnoser held to this
  one's false-alarm odds, and not told the sizes to expect, could name
  (:func:`benchmarks.oracle.accuracy_bound`): none before the oracle's detection, then as well as
  the best test between the fault and its nearest other fault (another mode at any size in its
  range) at even odds. The oracle knows the plant, the input and the fault's timing.
- false-positive episodes: episodes in which a component without a fault is labelled faulty
  after the warm-up, with an exact (Clopper-Pearson) 95% interval; the false-alarm rate as in
  :func:`benchmarks.metrics.false_alarm_rate` (per healthy component-sample before any fault).
- confusion: per component, samples after the warm-up by (true mode, label); from it
  :func:`healthy_labelled_faulty`, the share of the samples whose component is healthy that are
  labelled anything else, in every episode (false alarms, a fault's consequence named on another
  component, a label held past a fault's end or through an intermittent fault's off phases).

The score card file (``scorecard.json``, format :data:`FORMAT`; rates are shares in [0, 1],
accuracies in %, delays in samples, ``null`` where there is nothing to measure)::

    format, started, complete (every episode of every agent run: played or failed), versions {package: version}
    suite: name, version, env, env_kwargs, snr_db (nominal), scale, split ("held-out" or "validation"),
           episodes {single, double, fault_free, healthy_variation, varied}, distribution (the suite file's data)
    agents: {name: card}, each card:
        params, train_seconds, train_error, episodes_played, episodes_failed (raised or timed out),
        episodes_missing (not run yet), errors [first five],
        diagnose_seconds_per_episode {median, max},
        overall and modes {"component.mode": ...}, each: episodes, detection_rate, isolation_rate,
            diagnostic_accuracy, accuracy_after_ramp, detected_within {h: share}, delay_km_median,
            detected_within_curve {h: [...], share: [...]}, oracle_ratio_median, oracle_episodes,
            false_positive_episodes (share of these fault runs with another component flagged),
            with the bound also bound_after_ramp, bound_episodes;
            overall also worst_mode (its rates and accuracies are means over the modes),
        varied (one fault on another unit of the plant at another SNR): overall's statistics (no
            bound), with modes {"component.mode": accuracy_after_ramp}; nothing else counts these runs,
        double (the pairs whose second fault came before the plant failed): episodes, both_detected_rate,
            both_isolated_rate, diagnostic_accuracy, false_positive_episodes,
        false_positives {fault_free, healthy_variation}: episodes, count, rate, ci95 [low, high],
        false_alarm_rate {fault_free, healthy_variation}, oracle_gamma, oracle_gamma_exact,
        by_size, by_onset_phase, by_profile: [{key, episodes, detection_rate, isolation_rate,
            diagnostic_accuracy, accuracy_after_ramp, delay_km_median}] (size keys: the sign of the
            magnitude against neutral and the quartile of its interval, "+1" the smallest above),
        confusion {component: {truth [modes], labels [labels], counts [[...]]}} (every episode but the varied plant's)
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from scipy.stats import CensoredData, binomtest, ecdf

from benchmarks.metrics import ComponentScore, false_alarm_rate
from benchmarks.oracle import accuracy_bound, held_to, transient_run_length
from benchmarks.suite.episodes import Episode
from benchmarks.suite.spec import Suite
from fdd_envs import FaultSpec, PlantSchema

FORMAT = "fdd-bench-scorecard/1"
SIZE_BINS = 4  # quartiles of each mode's interval, from the end nearest no fault


def episode_detail(truth: np.ndarray, labels: np.ndarray, scenario: Sequence[FaultSpec], schema: PlantSchema) -> dict:
    """What the score card needs of an episode beside its scores (computed where it was played).

    ``truth`` and ``labels`` are ``(length, C)``. Returns ``confusion`` (per component, samples
    after the warm-up by true mode and label), ``span`` (per component, samples from its first
    to its last faulty one, inclusive; ``None`` if healthy) and ``after_ramp`` (accuracy % of an
    incipient fault from the end of its rise, ``None`` otherwise or if no sample is left).
    """
    truth, labels = np.asarray(truth), np.asarray(labels)
    warmup = min(schema.warmup, len(truth))
    confusion, span, after_ramp = [], [], []
    for c, component in enumerate(schema.components):
        n_modes, n_labels = len(component.modes), len(component.labels)
        pairs = truth[warmup:, c] * n_labels + labels[warmup:, c]
        confusion.append(np.bincount(pairs, minlength=n_modes * n_labels).reshape(n_modes, n_labels).tolist())
        window = np.flatnonzero(truth[:, c])
        span.append(int(window[-1] - window[0] + 1) if len(window) else None)
        spec = next((s for s in scenario if s.component == component.name), None)
        ramp = None
        if spec is not None and spec.profile == "incipient" and len(window):
            late = window[window >= spec.onset + spec.rise]
            if len(late):
                ramp = 100.0 * float((labels[late, c] == truth[late, c]).mean())
        after_ramp.append(ramp)
    return {"confusion": confusion, "span": span, "after_ramp": after_ramp}


def proportion(k: int, n: int) -> dict[str, Any]:
    """``k`` of ``n`` with its exact 95% interval."""
    if n == 0:
        return {"episodes": 0, "count": 0, "rate": None, "ci95": None}
    ci = binomtest(k, n).proportion_ci(0.95, method="exact")
    return {"episodes": n, "count": k, "rate": k / n, "ci95": [float(ci.low), float(ci.high)]}


def km_median(delays: Sequence[int | None], spans: Sequence[int]) -> float | None:
    """Kaplan-Meier median detection delay, a miss censored at its window's last delay
    (``span - 1``: undetected through every sample of it)."""
    events = [d for d in delays if d is not None]
    censored = [max(s - 1, 0) for d, s in zip(delays, spans, strict=True) if d is None]
    if not events:
        return None
    sf = ecdf(CensoredData(uncensored=events, right=censored)).sf
    below = np.flatnonzero(sf.probabilities <= 0.5)
    return float(sf.quantiles[below[0]]) if len(below) else None


class Run:
    """One played episode of the suite, as the score card reads it."""

    def __init__(self, episode: Episode, result: dict[str, Any], schema: PlantSchema):
        self.episode, self.result = episode, result
        self.scores = [ComponentScore(**s) for s in result["scores"]]
        self.detail = result["detail"]
        names = schema.component_names
        self.faulty = [names.index(f.component) for f in episode.faults]

    def faulty_score(self) -> ComponentScore:
        """The score of the (first) faulty component."""
        return self.scores[self.faulty[0]]

    @property
    def false_positive(self) -> bool:
        return any(s.false_positive for s in self.scores)


def _mean(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


def fault_stats(
    runs: Sequence[Run],
    horizons: Sequence[int],
    oracle: dict[int, np.ndarray],
    gamma: float,
    bounds: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
) -> dict:
    """Detection, isolation, accuracy, delays and the oracle ratio over single-fault runs; with
    ``bounds`` (detection and isolation curves and where each fault is on, by episode), the
    isolation bound."""
    if not runs:
        return {"episodes": 0}
    scores = [r.faulty_score() for r in runs]
    delays = [s.detection_delay for s in scores]
    spans = [r.detail["span"][r.faulty[0]] for r in runs]
    ramp = [
        r.detail["after_ramp"][r.faulty[0]] if r.episode.faults[0].profile == "incipient" else s.accuracy
        for r, s in zip(runs, scores, strict=True)
    ]
    ratios = []
    for r, d, s in zip(runs, delays, spans, strict=True):
        info = oracle.get(r.episode.index)
        if info is None:
            continue
        bound = transient_run_length(info[:s], gamma)
        if bound is not None:
            ratios.append(math.inf if d is None else (d + 1) / bound)
    median_ratio = float(np.median(ratios)) if ratios else None
    limits = []
    for r in runs:
        if bounds and r.episode.index in bounds:
            spec = r.episode.faults[0]
            start = spec.rise if spec.profile == "incipient" else 0
            limits.append(accuracy_bound(*bounds[r.episode.index], gamma, start))
    curve = np.unique(np.geomspace(1, max(max(spans, default=1), 2), 25).astype(int))
    return {
        "episodes": len(runs),
        "detection_rate": float(np.mean([d is not None for d in delays])),
        "isolation_rate": float(np.mean([s.isolation_delay is not None for s in scores])),
        "diagnostic_accuracy": float(np.mean([s.accuracy for s in scores])),
        "accuracy_after_ramp": _mean(ramp),
        "detected_within": {str(h): float(np.mean([d is not None and d <= h for d in delays])) for h in horizons},
        "delay_km_median": km_median(delays, spans),
        "detected_within_curve": {
            "h": curve.tolist(),
            "share": [float(np.mean([d is not None and d <= h for d in delays])) for h in curve],
        },
        "oracle_ratio_median": None if median_ratio is None or math.isinf(median_ratio) else median_ratio,
        "oracle_episodes": len(ratios),
        "false_positive_episodes": float(np.mean([r.false_positive for r in runs])),
        **({"bound_after_ramp": _mean(limits), "bound_episodes": len(limits)} if bounds else {}),
    }


def _sign(spec: FaultSpec, schema: PlantSchema) -> str:
    neutral = schema.component(spec.component).fault(spec.mode).neutral
    return "+" if spec.magnitude is None or spec.magnitude >= neutral else "-"


def _breakdown(runs: Sequence[Run], key, horizons, oracle, gamma) -> list[dict[str, Any]]:
    groups: dict[Any, list[Run]] = defaultdict(list)
    for r in runs:
        k = key(r)
        if k is not None:
            groups[k].append(r)
    rows = []
    for k in sorted(groups, key=str):
        stats = fault_stats(groups[k], horizons, oracle, gamma)
        kept = (
            "episodes",
            "detection_rate",
            "isolation_rate",
            "diagnostic_accuracy",
            "accuracy_after_ramp",
            "delay_km_median",
        )
        rows.append({"key": k, **{n: stats[n] for n in kept}})
    return rows


def _per_mode(
    runs: Sequence[Run], schema: PlantSchema, horizons, oracle, gamma, bounds=None
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """The statistics of single-fault ``runs`` over all of them, every mode counting once
    whatever episodes failed (with the worst mode), and per mode."""
    modes = {}
    for component, mode in schema.system_states[1:]:
        own = [r for r in runs if (r.episode.faults[0].component, r.episode.faults[0].mode) == (component, mode)]
        modes[f"{component}.{mode}"] = fault_stats(own, horizons, oracle, gamma, bounds)
    measured = [m for m in modes.values() if m["episodes"]]
    overall = fault_stats(runs, horizons, oracle, gamma, bounds)
    if measured:
        for key in ("detection_rate", "isolation_rate", "diagnostic_accuracy", "accuracy_after_ramp"):
            overall[key] = _mean(m[key] for m in measured)
        if bounds:
            overall["bound_after_ramp"] = _mean(m["bound_after_ramp"] for m in measured)
        overall["worst_mode"] = min(
            ((k, m["diagnostic_accuracy"]) for k, m in modes.items() if m["episodes"]), key=lambda x: x[1]
        )[0]
    return overall, modes


def agent_card(
    suite: Suite,
    schema: PlantSchema,
    episodes: Sequence[Episode],
    results: dict[int, dict[str, Any]],
    oracle: dict[int, np.ndarray],
    bounds: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
) -> dict[str, Any]:
    """The score card of one diagnoser: ``results`` by episode index (missing or failed: not played);
    ``bounds``: the isolation bound's curves (:func:`fault_stats`)."""
    played = [Run(e, results[e.index], schema) for e in episodes if results.get(e.index, {}).get("status") == "done"]
    by_group: dict[str, list[Run]] = defaultdict(list)
    for r in played:
        by_group[r.episode.group].append(r)
    gamma, exact = held_to([s for r in by_group["fault_free"] for s in r.scores])
    H = suite.delay_horizons
    single = by_group["single"]
    overall, modes = _per_mode(single, schema, H, oracle, gamma, bounds)
    varied, varied_modes = _per_mode(by_group["varied"], schema, H, oracle, gamma)
    # Pairs whose second fault came at all (a plant that failed under the first ends the episode).
    double = [r for r in by_group["double"] if all(r.scores[c].faulty for c in r.faulty)]
    both = [[r.scores[c] for c in r.faulty] for r in double]
    K = schema.decision_interval
    timed = suite.timing is not None
    card = {
        "diagnose_seconds_per_episode": _spread([r.result.get("diagnose_seconds") for r in played]),
        "episodes_played": len(played),
        "episodes_failed": sum(r.get("status") != "done" for r in results.values()),
        "episodes_missing": sum(e.index not in results for e in episodes),
        "errors": sorted({r.get("error", "") for r in results.values() if r.get("status") != "done"})[:5],
        "overall": overall,
        "modes": modes,
        # One fault on another unit of the plant at another SNR: the same statistics, per mode
        # its accuracy after the ramp.
        "varied": varied | {"modes": {k: m.get("accuracy_after_ramp") for k, m in varied_modes.items()}},
        "double": {
            "episodes": len(double),
            "both_detected_rate": _mean(float(all(s.detection_delay is not None for s in b)) for b in both),
            "both_isolated_rate": _mean(float(all(s.isolation_delay is not None for s in b)) for b in both),
            "diagnostic_accuracy": _mean(float(np.mean([s.accuracy for s in b])) for b in both),
            "false_positive_episodes": _mean(float(r.false_positive) for r in double),
        },
        "false_positives": {
            group: proportion(sum(r.false_positive for r in by_group[group]), len(by_group[group]))
            for group in ("fault_free", "healthy_variation")
        },
        "false_alarm_rate": {
            group: false_alarm_rate([s for r in by_group[group] for s in r.scores])
            for group in ("fault_free", "healthy_variation")
        },
        "oracle_gamma": gamma,
        "oracle_gamma_exact": exact,
        "by_size": _breakdown(
            single,
            lambda r: None if math.isnan(r.episode.sizes[0]) else f"{_sign(r.episode.faults[0], schema)}{min(int(r.episode.sizes[0] * SIZE_BINS), SIZE_BINS - 1) + 1}",
            H, oracle, gamma,
        ),
        "by_onset_phase": _breakdown(single, lambda r: r.episode.faults[0].onset % K if timed else None, H, oracle, gamma),
        "by_profile": _breakdown(single, lambda r: r.episode.faults[0].profile if timed else None, H, oracle, gamma),
        "confusion": _confusion([r for r in played if r.episode.group != "varied"], schema),
    }  # fmt: skip
    return card


def _spread(values: Iterable[float | None]) -> dict[str, float] | None:
    kept = [v for v in values if v is not None]
    return {"median": float(np.median(kept)), "max": float(np.max(kept))} if kept else None


def healthy_labelled_faulty(card: dict[str, Any]) -> float | None:
    """The share of the samples whose component is healthy labelled anything but healthy, over
    every played episode (but the varied plant's) and component after the warm-up, from
    ``card["confusion"]`` (``None``: no such sample)."""
    counts = [np.asarray(c["counts"], np.int64) for c in card.get("confusion", {}).values()]
    healthy = sum(int(c[0].sum()) for c in counts)
    return sum(int(c[0, 1:].sum()) for c in counts) / healthy if healthy else None


def _confusion(runs: Sequence[Run], schema: PlantSchema) -> dict[str, Any]:
    out = {}
    for c, component in enumerate(schema.components):
        total = np.zeros((len(component.modes), len(component.labels)), np.int64)
        for r in runs:
            total += np.asarray(r.detail["confusion"][c], np.int64)
        out[component.name] = {
            "truth": list(component.modes),
            "labels": list(component.labels),
            "counts": total.tolist(),
        }
    return out
