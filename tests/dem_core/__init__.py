"""Tests of dem_core: its subpackages in the folders below; the punch test (dem_core.punch) here."""
