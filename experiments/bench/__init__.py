"""Benchmark suites; one module per suite, dispatched by `experiments.benchmark`."""
