import pytest

from turretd.config import load_turret


@pytest.fixture(scope="session")
def paper_bare():
    return load_turret("paper-bare")


@pytest.fixture(scope="session")
def geared():
    return load_turret("geared-50kg")
