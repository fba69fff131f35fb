"""Benchmarks that print figures (run by `sar-viz bench`); never timed tests."""
