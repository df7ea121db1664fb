"""The test suite, a package: each folder mirrors the package it tests (tests/dem_core/engine/
tests dem_core.engine), so a test module is named by its folder (tests.models.test_fmus) and two
folders may hold modules of the same name; tests/support holds the code the tests share
(imported as tests.support.<module>), tests/project the checks over the whole project."""
