"""``python -m plant``: the plant node, exactly ``cdc-sil plant`` (same options and errors)."""

import sys

from tools.cli import main

sys.exit(main(["plant", *sys.argv[1:]]))
