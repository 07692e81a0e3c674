"""The front door: CLI, sweeps on Ray, the Zarr result store, statistics and reports.

In Python, ``orchestrator.open_store(path).frame()`` is a store's rows as a pandas DataFrame and
``.compare(baseline)`` its paired tests.
"""

import dalewm  # noqa: F401  - chooses the matmul path before anything imports torch


def open_store(path):
    """A result store opened for reading: ``.frame(metric=None, **where)`` gives its rows and
    ``.compare(baseline, metric=None)`` its paired tests (pandas DataFrames)."""
    from orchestrator.results_frame import open_store as _open

    return _open(path)
