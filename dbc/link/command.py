"""The node commands' run wrapper and the entry-point error policy.

``cdc-sil plant``/``python -m plant`` and ``cdc-sil ecu``/``python -m ecu`` differ in their
options and their app; everything around the node is :func:`run_node`: signals, realtime
priority, opening the bus, the node's run (which freezes the heap and times itself), a clean
shutdown, and the stats file written last (its appearance means the node is done).

:func:`guarded` is the error policy of every entry point (the nodes' mains here, the rest
through :mod:`tools.errors`, which builds on it): an error of :func:`expected_errors` (bad
input, an unreadable file, a bus that cannot be opened) becomes one line
``PROG: error: MESSAGE`` on stderr and exit code :data:`EXIT_ERROR`; with ``--debug``
(:func:`add_debug_argument`) the traceback is shown instead; Ctrl-C exits with
:data:`EXIT_INTERRUPTED`. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any, Callable, Sequence

if TYPE_CHECKING:
    from dbc.link.node import NodeBase

#: exit code of an entry point stopped by bad input (argparse's own usage errors use it too)
EXIT_ERROR = 2
#: exit code of an entry point stopped by Ctrl-C (128 + SIGINT, as a shell reports it)
EXIT_INTERRUPTED = 130


def add_node_arguments(parser: argparse.ArgumentParser, *, quiet_help: str) -> None:
    """The options every node command has: ``--stats-file``, ``--rt-priority``, ``--quiet`` and
    the bus options (:func:`dbc.link.options.add_bus_arguments`)."""
    from dbc.link.options import add_bus_arguments

    parser.add_argument("--stats-file", metavar="FILE", help="write the final stats JSON here (default: stdout)")
    parser.add_argument("--rt-priority", type=int, metavar="PRIO",
                        help="run under SCHED_FIFO at PRIO (1..99) for low cycle jitter (needs CAP_SYS_NICE)")
    parser.add_argument("--quiet", action="store_true", help=quiet_help)
    add_bus_arguments(parser)


def say(line: str) -> None:
    """One line on stderr, flushed (a supervisor waits for some of them)."""
    print(line, file=sys.stderr, flush=True)


def run_node(args: argparse.Namespace, name: str, make_node: Callable[..., "NodeBase"], *,
             ready: str | None, on_event: Callable[[dict], None] | None = None,
             finished: Callable[[dict], None] | None = None,
             outputs: Callable[[dict], None] | None = None,
             summary: Callable[[dict], list[str]] | None = None) -> tuple[dict, int]:
    """Run one node as a command; returns ``(stats, exit code)``.

    Parameters
    ----------
    args : argparse.Namespace
        With the options of :func:`add_node_arguments`.
    name : str
        ``"plant"`` or ``"ecu"``: the prefix of every stderr line.
    make_node : callable
        ``make_node(bus, stop=, reopen=, on_event=)`` -> the node.
    ready : str, optional
        Printed as ``NAME: READY`` once the bus is open (a supervisor starts the next process
        on it); None prints nothing.
    on_event : callable, optional
        Peer and bus events (default: one stderr line each).
    finished : callable, optional
        Called with the stats right after the loop, before the bus is closed.
    outputs : callable, optional
        Writes the node's other files, after the bus is closed and before the stats file.
    summary : callable, optional
        The closing lines for stderr from the stats (left out with ``--quiet``).

    The exit code is 0, or 128 + the signal that stopped the node.
    """
    from dbc.link.errors import OptionError
    from dbc.link.events import announcer
    from dbc.link.options import open_bus, reopener
    from dbc.link.realtime import set_realtime_priority
    from dbc.link.stats import emit_stats
    from dbc.link.stop import StopFlag

    if args.rt_priority is not None and not 1 <= args.rt_priority <= 99:
        raise OptionError(f"--rt-priority must be in 1..99, got {args.rt_priority}")
    stop = StopFlag().install()
    node = bus = None
    try:
        if args.rt_priority is not None:
            say(f"{name}: {set_realtime_priority(args.rt_priority)}")
        bus = open_bus(args)
        if ready is not None:
            say(f"{name}: {ready}")
        node = make_node(bus, stop=stop, reopen=reopener(args),
                         on_event=on_event if on_event is not None else announcer(name))
        stats = node.run()
        if finished is not None:
            finished(stats)
    finally:
        try:
            if node is not None:
                node.link.shutdown()  # the link's bus: a reconnect may have replaced ``bus``
            elif bus is not None:
                bus.shutdown()
        finally:
            stop.restore()
    if outputs is not None:
        outputs(stats)
    emit_stats(stats, args.stats_file)
    if summary is not None and not args.quiet:
        for line in summary(stats):
            print(line, file=sys.stderr)
    return stats, stop.exit_code


def expected_errors(*extra: type[BaseException]) -> tuple[type[BaseException], ...]:
    """What an entry point reports as one line: the dbc package's errors (this runtime's
    included), ``OSError``, ``ValueError``, python-can's errors, and ``extra`` (a package's
    own base error)."""
    import can

    from dbc.errors import DbcError

    return (DbcError, OSError, ValueError, can.CanError, *extra)


def one_line(exc: BaseException) -> str:
    """The first line of the error's message (its class name when it has none)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def add_debug_argument(parser: argparse.ArgumentParser, **kwargs: Any) -> None:
    """``--debug``: show the traceback instead of the one-line error."""
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors", **kwargs)


def guarded(prog: str, work: Callable[[], Any], *, expected: tuple[type[BaseException], ...],
            debug: bool = False, interrupted_prog: str | None = None) -> int:
    """Run ``work()`` under the error policy of the module doc; its exit code (None counts as 0).

    ``prog`` prefixes the error line, ``interrupted_prog`` (default ``prog``) the
    "interrupted" line.
    """
    try:
        return int(work() or 0)
    except KeyboardInterrupt:
        print(f"{interrupted_prog or prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except expected as exc:
        if debug:
            raise
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR


def node_main(prog: str, description: str, add_arguments: Callable[[argparse.ArgumentParser], None],
              run: Callable[[argparse.Namespace], int | None], argv: Sequence[str] | None,
              expected: tuple[type[BaseException], ...] = (), name: str | None = None) -> int:
    """``main(argv)`` of a ``python -m`` process: its parser (with ``--debug``), then
    ``run(args)`` under :func:`guarded`, errors prefixed with ``name`` (default ``prog``)."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_arguments(parser)
    add_debug_argument(parser)
    args = parser.parse_args(None if argv is None else list(argv))
    return guarded(name or prog, lambda: run(args), expected=expected_errors(*expected), debug=args.debug)
