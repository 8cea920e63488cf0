"""Analyses of finished runs: failure sets, modes, confirmation rollouts, falsification."""
