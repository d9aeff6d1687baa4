"""Evaluation harness: data sets laid out like shared/data/stereo, metrics, baselines."""
