"""``python -m ecu``: the ECU node, exactly ``cdc-sil ecu`` (same options and errors)."""

import sys

from tools.cli import main

sys.exit(main(["ecu", *sys.argv[1:]]))
