"""Closed-loop simulation: the closed loop, signals and metrics, scenarios, single runs."""
