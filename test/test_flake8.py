"""The standard ament flake8 check over the package and its tests."""

import os

from ament_flake8.main import main_with_errors
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    """No flake8 errors with the ament configuration (99 columns, single quotes)."""
    paths = [os.path.join(ROOT, p) for p in ('cspr_dynamic_traj', 'test', 'setup.py')]
    rc, errors = main_with_errors(argv=paths)
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
