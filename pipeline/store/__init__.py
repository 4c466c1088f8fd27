"""On-disk formats of a run: the cascade cube, the results dataset, shard files, the catalog.

Knows zarr and xarray; knows nothing about Dask scheduling (docs/README.md#layers).
"""
