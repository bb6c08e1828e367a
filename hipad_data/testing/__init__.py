"""Synthetic data for tests and the demo: source-format generators and directly built clips."""
