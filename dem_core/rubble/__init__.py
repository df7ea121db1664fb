"""Rubble pieces and the keel they fill: the piece generator and the keel geometry and piece counts of a scene."""
