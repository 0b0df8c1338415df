"""Benchmarks: `make bench` (python -m bench) prints every table; timing lives here, never in tests."""
