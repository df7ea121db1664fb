"""Tests of dem_core.ridge."""
