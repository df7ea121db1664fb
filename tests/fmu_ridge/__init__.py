"""Tests of fmu_ridge."""
