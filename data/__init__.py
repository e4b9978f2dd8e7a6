"""AssistDLO's bundled data, installed as the package ``assistdlo.data``.

``ropes.toml`` (rope properties), ``topics.toml`` (the default topic map), ``samples/``
(the sample trial as a ROS 1 bag and an MCAP, with its segmenter prompts) and ``study/``
(the reconstructed study tables). Code finds this folder with
:func:`assistdlo.ropes.data_dir`, never by a path relative to the source tree.
"""
