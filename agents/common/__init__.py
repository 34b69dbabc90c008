"""Pieces several diagnosers share: units and their taps (:mod:`~agents.common.units`), the
time-delay networks (:mod:`~agents.common.networks`), streaming residual filters
(:mod:`~agents.common.residuals`), ARX models (:mod:`~agents.common.arx`) and training
rollouts (:mod:`~agents.common.rollout`)."""
