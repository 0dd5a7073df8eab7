"""Test-wide set-up and helpers: DDS stays on this machine, each test on a domain of its own."""

import os
import random
import sys

# CSPR_TEST_DOMAINS='lo-hi' confines every domain id the tests pick to that range, so that
# test runs side by side on one machine (two checkouts, a developer and CI) never meet.
DOMAIN_RANGE = tuple(int(x) for x in os.environ.get('CSPR_TEST_DOMAINS', '1-100').split('-'))


def new_domain_id() -> int:
    """Return a random ROS domain id within CSPR_TEST_DOMAINS (default 1-100)."""
    return random.SystemRandom().randint(*DOMAIN_RANGE)


os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(new_domain_id()))
# A venv install of the ROS 2 wheels keeps its ament index under sys.prefix.
if not os.environ.get('AMENT_PREFIX_PATH'):
    os.environ['AMENT_PREFIX_PATH'] = sys.prefix
