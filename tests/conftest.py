"""Test-session settings: caches go to a temporary folder, never the user's home."""
import os
import tempfile

os.environ.setdefault("RIDGE_CACHE_DIR", tempfile.mkdtemp(prefix="ridge-test-cache-"))
