"""Test-session settings: caches go to a temporary folder (removed afterwards), never the home."""
import os
import shutil
import tempfile

_CACHE_DIR = None
if "RIDGE_CACHE_DIR" not in os.environ:
    _CACHE_DIR = tempfile.mkdtemp(prefix="ridge-test-cache-")
    os.environ["RIDGE_CACHE_DIR"] = _CACHE_DIR


def pytest_sessionfinish(session, exitstatus):
    if _CACHE_DIR is not None:
        shutil.rmtree(_CACHE_DIR, ignore_errors=True)
