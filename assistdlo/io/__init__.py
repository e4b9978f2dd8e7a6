"""Logged trials: ROS 1 / ROS 2 bag and MCAP readers, topic map, Foxglove MCAP writer.

Format adapters only: this package imports the base layer (types, parameter
sections, errors, files) and nothing of perception, assistance or replay
(docs/architecture.md); the replay itself is :mod:`assistdlo.replay`.

Modules
-------
readers
    :func:`~assistdlo.io.readers.open_log` picks a reader by the file's magic
    bytes: ROS 1 ``.bag`` and ROS 2 bag folders (sqlite3 or mcap storage) via
    ``rosbags``' public ``Reader`` classes and a cached ``Typestore``, plain
    ``.mcap`` (ros1, ros2 or protobuf profile)
    via ``mcap`` and its decoders; :func:`~assistdlo.io.readers.merge_messages`
    merges logs on ``(log time, bag index, sequence)``.
writers
    ROS 1 bag (uncompressed, readable by Debian's ``rosbag``), ROS 2 bag
    folders and MCAP with the ROS profiles, all written atomically.
topics
    :class:`~assistdlo.io.topics.TopicMap`, defaults = ``data/topics.toml``.
decode, tf, trial
    Messages -> AssistDLO types (REP 118 image encodings, CameraInfo ``K``/``k``),
    the TF buffer (Slerp + lerp, chains, :class:`~assistdlo.errors.MissingTransformError`),
    and :class:`~assistdlo.io.trial.TrialLog`, a trial as typed events in log order.
foxglove_out
    :class:`~assistdlo.io.foxglove_out.ReplayMcapWriter`, the Foxglove MCAP that
    :func:`~assistdlo.replay.run.replay_trial` writes (with its JSON summary and
    timing JSON; :func:`~assistdlo.replay.batch.replay_batch` runs many trials).
audit, procs
    Stream and stamp audits of a log; worker-process helpers (parent-death signal,
    folder locks, stale temporaries).
synthetic
    A tiny seeded log with every message kind, for tests.

Determinism
-----------
For the same logs and parameters, ``<trial>.<mode>.mcap``, ``<trial>.<mode>.summary.json``
and the batch ``index.csv`` are byte-identical whatever ``--workers`` or
executor; ``<trial>.<mode>.timing.json`` (wall-clock latencies per stage, real-time
factor) is the only output that changes between runs. (:func:`~assistdlo.replay.run.replay_trial`
called from Python names them ``<trial>.*``.)

Replay of the bundled sample, then open the result in Foxglove (File > Open
local file, or ``foxglove-studio reports/replay/sample_trial.sa-cbf.mcap``)::

    assistdlo replay data/samples/sample_trial.bag --mode sa-cbf --out reports/replay
    assistdlo replay 'logs/*.bag' --workers 2 --out reports/replay   # batch + index.csv
"""
