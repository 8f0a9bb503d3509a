"""Policies, rollouts and the metrics that compare them."""
