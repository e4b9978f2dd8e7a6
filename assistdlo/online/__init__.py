"""The live runner: MuJoCo simulator and ROS 1 backends, watchdogs, Foxglove server.

The only package that touches wall-clock time or threads.
"""
