"""Simulated worlds of ppsr_ros (pure numpy) and their thin ROS 2 nodes."""

__all__: list[str] = []
