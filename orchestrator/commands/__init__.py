"""One module per CLI subcommand: each has ``register(subparsers)`` and ``run(args) -> int``."""

COMMANDS = ("collect", "train", "evaluate", "diagnose", "sweep", "status", "query", "compare", "report", "numerics")
