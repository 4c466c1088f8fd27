"""Sweeps: the spec (TOML, validated, frozen), the plan (pure) and the runner (the only Dask code).
"""
