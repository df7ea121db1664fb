"""Tests of dem_core.rubble."""
