"""The front door: CLI, sweeps on Ray, the Zarr result store, statistics and reports."""
