"""Experiments built on the simulator: reproduction of the paper."""
