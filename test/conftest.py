"""Test-wide set-up: DDS stays on this machine, with a domain id of its own per run."""

import os
import random
import sys

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))
# A venv install of the ROS 2 wheels keeps its ament index under sys.prefix.
if not os.environ.get('AMENT_PREFIX_PATH'):
    os.environ['AMENT_PREFIX_PATH'] = sys.prefix
