"""The standard ament pep257 docstring check."""

import os

from ament_pep257.main import main
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    """No docstring style errors."""
    rc = main(argv=[os.path.join(ROOT, 'cspr_dynamic_traj'), os.path.join(ROOT, 'test')])
    assert rc == 0, 'Found code style errors / warnings'
