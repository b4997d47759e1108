"""Metrics for every task and the papers' tables."""
