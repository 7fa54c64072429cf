"""Benchmarks of the hot paths: `make bench` (python -m bench)."""
