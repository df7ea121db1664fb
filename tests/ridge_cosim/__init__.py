"""Tests of ridge_cosim."""
