"""Tests of dem_core.io."""
