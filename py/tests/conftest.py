"""What the suite needs from its environment: on CI (`CI` set, as `.ci/run` is run) a
missing oracle or tool fails the test instead of skipping it, so a green run has checked
everything it claims."""

import importlib
import os

import pytest


def require_module(name):
    """The module `name`; skipped where it is not installed, a failure on CI."""
    try:
        return importlib.import_module(name)
    except ImportError as e:
        if os.environ.get("CI"):
            pytest.fail(f"{name} is not installed, and CI must run this test: {e}")
        pytest.skip(f"{name} is not installed", allow_module_level=True)


def require_cli():
    """The scanservo binary of `SCANSERVO_CLI` (scripts/test.sh sets it); skipped without
    it, a failure on CI."""
    cli = os.environ.get("SCANSERVO_CLI")
    if not cli:
        if os.environ.get("CI"):
            pytest.fail("SCANSERVO_CLI is not set, and CI must run this test (scripts/test.sh sets it)")
        pytest.skip("set SCANSERVO_CLI to the scanservo binary (scripts/test.sh does)")
    return cli
