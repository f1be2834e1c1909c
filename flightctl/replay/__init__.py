"""Replay of recorded flights through the companion, estimator and controller (``flightctl replay``)."""
