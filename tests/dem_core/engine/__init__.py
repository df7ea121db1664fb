"""Tests of dem_core.engine."""
