"""The ``cdc-sil`` command line: argument parsing and wiring only."""
