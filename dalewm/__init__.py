"""DA-LeWM lab: the science (tasks, data, world models, planning, diagnostics), importable without Ray."""

__version__ = "0.1.0"

# Before anything imports torch: choose MKL's matmul path for this process (dalewm/numerics.py).
from dalewm import numerics as _numerics  # noqa: E402

_numerics.activate()
