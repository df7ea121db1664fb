"""Studies built on the DEM core: ensembles and parameter sweeps on Dask (:mod:`studies.sweep`,
summaries in :mod:`studies.summary`)."""
