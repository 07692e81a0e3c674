"""Datasets: collection from a policy, the Zarr layout, the trajectory split, clips and normalisation."""
