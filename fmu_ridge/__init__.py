"""The DEM ridge packaged as an FMI 2.0 co-simulation FMU (pythonfmu): ship state in, ridge force out."""
