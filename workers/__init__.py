"""Thin Ray actors and tasks around dalewm: simulation workers, the model server, trainer and collector."""
