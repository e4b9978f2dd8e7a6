"""The live runner: MuJoCo simulator and ROS 1 backends, watchdogs, Foxglove server.

The only package that touches wall-clock time or threads.

Modules
-------
``interface``
    :class:`RobotInterface` (frames, human input, robot state in; commands out).
``runner``
    :class:`Runner`: one 100 Hz loop for every backend, perception per camera off
    the control thread, run-time mode switches, watchdogs, safety clamp, recording.
``perception``
    Schedulers: worker threads (real time) or a fixed simulated latency (deterministic).
``mjcf``, ``sim``, ``render``, ``simrobot``, ``operator``
    The MuJoCo workcell (capsule-chain rope from ``data/ropes.toml``, mocap grippers
    with weld grasps, wrist + main cameras rendered offscreen), the scripted VR operator
    and the simulator backend.
``ros1``
    The rospy node with the replay topic map.
``record``
    Session recording (ROS 1 bag / MCAP) that ``assistdlo replay --mode recorded``
    reproduces to 1e-9.
``live``
    The Foxglove WebSocket server (replay's MCAP schemas).
``session``
    :func:`run_sim_session`: a whole simulated session in one call.

>>> from assistdlo.online.session import run_sim_session    # doctest: +SKIP
>>> run_sim_session(params, mode="sa-cbf", duration_s=5, record="s.mcap")  # doctest: +SKIP
"""
