"""Skips of the tests that need an optional part: a Vulkan device, Blender's bpy.

Where CI installed the part it sets ``ICEMELT_REQUIRE_VULKAN=1`` or
``ICEMELT_REQUIRE_BPY=1`` (see .ci/run); a missing part then fails the test instead of
skipping it quietly.
"""
import os

import pytest


def skip_unless_required(part: str, why: str):
    """Skip the test because ``part`` ("vulkan", "bpy") is missing, or fail it where
    ICEMELT_REQUIRE_<PART>=1 says this run must have it."""
    var = f"ICEMELT_REQUIRE_{part.upper()}"
    if os.environ.get(var) == "1":
        pytest.fail(f"{why} (and {var}=1 says this run has it)", pytrace=False)
    pytest.skip(why)
