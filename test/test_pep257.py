"""The standard ament pep257 docstring check."""

from ament_pep257.main import main
import pytest


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    """No docstring style errors."""
    rc = main(argv=['.', 'test'])
    assert rc == 0, 'Found code style errors / warnings'
