"""Make ament_index usable when no ROS workspace has been sourced."""

import os
import sys


def ensure_ament_prefix_path() -> str:
    """Set AMENT_PREFIX_PATH to sys.prefix when unset; return its value."""
    # A pip/venv install of the ROS wheels lays share/ under sys.prefix but sets no
    # environment, so ament_index would find no package at all without this default.
    value = os.environ.get('AMENT_PREFIX_PATH', '')
    if not value:
        value = sys.prefix
        os.environ['AMENT_PREFIX_PATH'] = value
    return value
