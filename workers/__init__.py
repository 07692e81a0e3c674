"""Thin Ray actors and tasks around dalewm: simulation workers, the model server, trainer and collector."""

import dalewm  # noqa: F401  - chooses the matmul path before any worker module imports torch
