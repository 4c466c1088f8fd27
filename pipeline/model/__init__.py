"""Physics of docs/model.md as pure functions on numbers and numpy arrays (CGS units).

No module in this package imports dask, zarr or xarray, touches files or prints.
"""
