"""Tests of ridge_cli."""
