"""Tests of ridge_studies."""
