"""Tests of dem_core.config."""
