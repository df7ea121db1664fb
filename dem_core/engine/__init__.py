"""The DEM engine: world state, geometry, broad and narrow phase, contact law, forces, integration, sleeping, threads, the simulation and its effects registry."""
