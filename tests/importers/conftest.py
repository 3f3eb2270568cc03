"""Fixtures of the importer tests: one short simulated drive, shared by the test modules."""

from __future__ import annotations

import pytest
from importer_drive import make_drive
from scipy.spatial.transform import Rotation


@pytest.fixture(scope="session")
def drive():
    """A 40 s drive with the phone tilted in a windscreen mount and moved at 20 s."""
    before = Rotation.from_euler("xyz", [70.0, 5.0, -20.0], degrees=True)
    after = Rotation.from_euler("xyz", [-30.0, 160.0, 45.0], degrees=True)
    return make_drive(before=before, after=after, change_at_s=20.0)
