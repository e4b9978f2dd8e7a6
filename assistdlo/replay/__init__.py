"""Replay of logged trials: the deterministic replay, batches, summaries, the perception cache and audits."""
