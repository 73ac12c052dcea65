"""Evaluation of flown missions: trajectories.csv, summary.json metrics, plots, the Table-I study.

Everything here works from what the vehicles did (a trajectories table) plus the world, the
formation and the commanded slots, so `simulate` and `sim run` share one implementation.
"""
