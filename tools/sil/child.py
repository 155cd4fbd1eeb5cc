"""``python -P -m tools.sil.child [--with-mf4] MODULE ARGS...``: run a SIL child process's module
without the optional log-format libraries it never uses.

python-can imports asammdf (and through it pandas) at ``import can`` whenever asammdf is
installed, for its MF4 reader and writer. A node, the hub, the injector or an adapter
emulator never reads or writes MF4, and that import costs each of them ~0.9 s of CPU and,
on a loaded 2-core machine, several seconds of start-up (measured: ``python -c "import can"``
0.25 s of CPU with asammdf kept out, 1.15 s with it). Marking the module as absent
(``sys.modules["asammdf"] = None``, Python's documented way to make an import fail) makes
python-can treat MF4 as unavailable in that process only; nothing else changes. The run's
logger keeps it when it writes an ``.mf4`` log (``--with-mf4``).
"""

from __future__ import annotations

import runpy
import sys

#: optional libraries python-can imports eagerly that no SIL child needs (unless asked)
UNUSED_IN_CHILDREN = ("asammdf",)


def skip_unused_log_libraries() -> None:
    """Mark :data:`UNUSED_IN_CHILDREN` absent in this process (before python-can is imported)."""
    for name in UNUSED_IN_CHILDREN:
        sys.modules.setdefault(name, None)  # type: ignore[assignment]


def main(argv: list[str]) -> None:
    with_mf4 = bool(argv) and argv[0] == "--with-mf4"
    if with_mf4:
        argv = argv[1:]
    if not argv:
        sys.exit("usage: python -m tools.sil.child [--with-mf4] MODULE [ARGS...]")
    if not with_mf4:
        skip_unused_log_libraries()
    module, args = argv[0], argv[1:]
    sys.argv = [module, *args]
    runpy.run_module(module, run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main(sys.argv[1:])
