"""Fixtures of the host matrix shared by its test modules."""
import pytest


@pytest.fixture(scope="module")
def ecos_engine():
    """cosim.engines.ecos, or a failure naming what is missing (the host matrix is never skipped)."""
    from cosim.engines import ecos

    why = ecos.available()
    if why:
        pytest.fail(why)
    return ecos
