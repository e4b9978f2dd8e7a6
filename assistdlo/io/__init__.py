"""Logged trials: ROS 1 / ROS 2 bag and MCAP readers, topic map, Foxglove MCAP writer."""
