"""Shared test set-up: hypothesis runs the same examples every time (a flaky test is a broken test), and a
zenoh router on a free loopback port for the tests of one module."""

import pytest
from hypothesis import settings
from zenoh_helpers import free_port, start_router, stop

settings.register_profile("fallin", derandomize=True, deadline=None, print_blob=True)
settings.load_profile("fallin")


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the world's numba kernels (or load their on-disk cache) once, before any test's time budget runs:
    in a fresh checkout the first compile takes seconds."""
    from fallin.world import kernels

    kernels.warm()


@pytest.fixture(scope="module")
def router_port():
    """A router of our own (`fallin router`) listening on 127.0.0.1 on a port picked for this module."""
    port = free_port()
    proc = start_router(port)
    try:
        yield port
    finally:
        assert stop(proc) == 0
