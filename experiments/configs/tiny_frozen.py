"""Tests: `tiny.py` on the frozen-feature path (make train's path), with a randomly initialised
frozen encoder (no pretraining phase) and the heads generating the next view's feature. The
heads' step compiles in about half the end-to-end step's time, so the tests of the machinery
around a run (sweeps, resume, benches) run on it; the end-to-end step keeps its own tests."""

from experiments.configs import tiny


def get_config():
    c = tiny.get_config()
    c.features.frozen = True
    c.features.encoder = "random"
    c.model.kwargs.generator = "feature"
    return c
