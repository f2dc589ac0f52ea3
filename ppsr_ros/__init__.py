"""ppsr_ros: predictive state representations with priors (P-PSR) on ROS 2.

The core (worlds in ``sim_nodes``, bag I/O, learning, planning) is numpy/scipy and never imports
rclpy; the nodes are thin adapters.
"""

__version__ = '0.1.0'

__all__ = ['__version__']
