"""Replay of logged trials: the deterministic replay, batches, summaries, the perception cache and audits.

Modules: :mod:`~assistdlo.replay.run` (``replay_trial``, ``replay_sweep``: the wiring),
:mod:`~assistdlo.replay.session` (the event loop, one handler per event kind),
:mod:`~assistdlo.replay.batch`, :mod:`~assistdlo.replay.summary`,
:mod:`~assistdlo.replay.perception_source` / ``perception_cache`` / ``perception_pool``
(perceive once, assist many: docs/replay-performance.md) and
:mod:`~assistdlo.replay.barrier_audit`.
"""
