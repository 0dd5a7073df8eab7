"""The analytic core, the generator logic and the physics never import ROS."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize('module', ['cspr_dynamic_traj.core', 'cspr_dynamic_traj.core.plan',
                                    'cspr_dynamic_traj.generator', 'cspr_dynamic_traj.sim',
                                    'cspr_dynamic_traj.sim.follower',
                                    'cspr_dynamic_traj.sim.drive',
                                    'cspr_dynamic_traj.sim.setpoint_scheduler',
                                    'cspr_dynamic_traj.sim.lockstep',
                                    'cspr_dynamic_traj.requests', 'cspr_dynamic_traj.stops',
                                    'cspr_dynamic_traj.stream', 'cspr_dynamic_traj.state_watch',
                                    'cspr_dynamic_traj.interpolation',
                                    'cspr_dynamic_traj.follow_watch'])
def test_importing_does_not_import_rclpy(module):
    """A fresh interpreter imports the module without pulling in rclpy or any rosidl code."""
    code = (f'import sys, {module}; bad = [m for m in sys.modules if m.startswith("rclpy") '
            'or m.startswith("rosidl") or m.endswith("_msgs")]; print(bad); '
            'sys.exit(1 if bad else 0)')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
