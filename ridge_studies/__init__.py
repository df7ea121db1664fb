"""Studies built on the DEM core: ensembles and parameter sweeps on Dask (:mod:`ridge_studies.sweep`,
summaries in :mod:`ridge_studies.summary`)."""
