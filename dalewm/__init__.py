"""DA-LeWM lab: the science (tasks, data, world models, planning, diagnostics), importable without Ray."""

__version__ = "0.1.0"
