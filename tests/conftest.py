"""Shared test set-up: DDS stays on loopback, every run gets its own ROS domain."""

import os
import random

# Set before rclpy is imported anywhere: each pytest run talks only to itself.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 100)))
