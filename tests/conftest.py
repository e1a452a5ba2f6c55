"""Shared test setup: start Taichi once per test session, on the CPU."""
import pytest


@pytest.fixture(scope="session", autouse=True)
def taichi_runtime():
    from icemelt import runtime

    return runtime.init("cpu")
