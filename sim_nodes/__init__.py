"""Simulated worlds of ppsr_ros (numpy, no ROS) and their thin ROS 2 nodes."""

__all__: list[str] = []
