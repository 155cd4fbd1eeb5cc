"""``python -m tools.hub``: the SIL hub alone, exactly ``cdc-sil bus`` (same options and errors)."""

import sys

from tools.cli import main

sys.exit(main(["bus", *sys.argv[1:]]))
