"""Monte Carlo campaigns (``formation sweep``): grid + perturbation specs (:mod:`.spec`), one run as a task
(:mod:`.runs`, :mod:`.mavlink`), the Dask driver and the Parquet table (:mod:`.engine`), the report
(:mod:`.report`). App layer: it flies through :mod:`formation.simulate` or ``formation sim`` / ``gcs``."""
