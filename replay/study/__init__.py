"""Accuracy studies: a scenario family (dispersions) crossed with extraction methods and measurement models,
run on a local process pool or a Dask cluster, resumable, with Parquet results (``opnav study``)."""
