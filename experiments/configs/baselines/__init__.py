"""Configs of the paper's baselines (random walk, TD-A3C, GLA3C, LSTM-Nav, HAUSR)."""
