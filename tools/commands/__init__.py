"""Subcommand modules of ``cdc-sil``: each has ``add_arguments(parser)`` and ``run(args) -> int``."""
