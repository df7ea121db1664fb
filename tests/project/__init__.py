"""Checks over the whole project: the import contract, function sizes, the suite's markers, the examples."""
