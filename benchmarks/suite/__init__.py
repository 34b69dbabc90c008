"""The held-out scenario suite: the benchmark's standard score.

Per env a versioned distribution of scenarios (:mod:`benchmarks.suite.spec`, a TOML file), its
episodes drawn with seeds no diagnoser trains on (:mod:`benchmarks.suite.episodes`), run on a
sweep backend into a resumable store (:mod:`benchmarks.suite.run`), and scored into a score card
(:mod:`benchmarks.suite.score`, :mod:`benchmarks.suite.report`). ``fdd-bench suite`` runs it.
"""

from benchmarks.suite.episodes import Episode, draw_episodes
from benchmarks.suite.run import SuiteSettings, plan, score_cards, suite_settings
from benchmarks.suite.spec import Suite, check_suite, load_suite, parse_suite, read_suite

__all__ = [
    "Episode",
    "Suite",
    "SuiteSettings",
    "check_suite",
    "draw_episodes",
    "load_suite",
    "parse_suite",
    "plan",
    "read_suite",
    "score_cards",
    "suite_settings",
]
