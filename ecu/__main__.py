"""``python -m ecu`` and ``cdc-sil ecu``: the ECU node alone on any bus, lockstep or realtime.

It steps the ECU app once per plant cycle (on PLANT_AccelAxle) and runs until SIGINT/SIGTERM,
``--exit-when-plant-gone S`` without a plant cycle, ``--idle-exit-s`` of silence after the
plant was seen, or ``--max-cycles`` (see :data:`LIFETIME`). The final stats go to
``--stats-file`` (JSON) or as one JSON line on stdout.

``--nvm FILE`` is the ECU's non-volatile memory (fault memory, a calibration written by a
tester, failed SecurityAccess attempts; :mod:`ecu.diag.nvm`): read at start, written
atomically when it changed (at most once a second) and at stop, so the fault memory
survives a restart. A calibration written by a tester overrides the configuration's beta
table and confirmation margin.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

HELP = "the ECU node alone on any bus (lockstep or realtime)"
#: the ECU's lifetime, as --help states it
LIFETIME = ("Lifetime: the ECU runs until SIGINT/SIGTERM (Ctrl-C). When the plant stops sending, the ECU "
            "counts it lost after --peer-timeout-s, steps on by itself into its failsafe and keeps sending "
            "its (failsafe) commands, as an ECU on a vehicle bus outlives any one sender; a recording of a "
            "hand-started run therefore ends with failsafe frames. To end it with the plant, give "
            "--exit-when-plant-gone S (exit S seconds after the last plant cycle, whatever else the bus "
            "carries) or --idle-exit-s S (exit after S seconds without any frame); --max-cycles N ends it "
            "after N steps. It exits 0 in every one of these cases.")
DESCRIPTION = ("Run the suspension ECU on a CAN bus: sensor frames in, damper commands, status and fault "
               "counters out. Without bus options it joins the SIL hub at 127.0.0.1:29536.\n\n" + LIFETIME)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dbc.link.command import add_node_arguments

    parser.add_argument("--config", metavar="FILE", help="ECU configuration TOML (keys = EcuConfig fields)")
    parser.add_argument("--tables", metavar="FILE", help="transfer-function table file (default: packaged)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep: time from the plant's cycle counter (default); realtime: wall clock")
    parser.add_argument("--peer-timeout-s", type=float, metavar="S",
                        help="wall time without plant cycles before the plant counts as lost "
                             "(default 1.0 lockstep, 0.05 realtime)")
    parser.add_argument("--idle-exit-s", type=float, metavar="S",
                        help="exit after this long without any frame once the plant was seen")
    parser.add_argument("--exit-when-plant-gone", type=float, metavar="S", dest="plant_gone_exit_s",
                        help="exit S seconds after the last plant cycle (PLANT_AccelAxle) once the plant was "
                             "seen (default: run until stopped)")
    parser.add_argument("--max-cycles", type=int, metavar="N", help="exit after N steps")
    parser.add_argument("--nvm", metavar="FILE",
                        help="non-volatile memory image (DTCs, written calibration): read at start, "
                             "written on change and at stop (default: none, memory lost at exit)")
    parser.add_argument("--secoc-key", metavar="FILE",
                        help="send the damper command authenticated (ECU_DamperCmdSecured: truncated AES-128-CMAC "
                             "and a freshness value) with the AES-128 key in FILE: 16 raw bytes or 32 hex digits; "
                             "the plant must have the same key (needs the 'secoc' extra)")
    parser.add_argument("--kernels", choices=("auto", "pure", "compiled"), default="auto",
                        help="the per-cycle integer work in pure Python or compiled with numba (the 'fast' "
                             "extra), bit for bit the same output; auto: compiled when numba is installed "
                             "(default auto)")
    add_node_arguments(parser, quiet_help="no messages on stderr")


class NvmFile:
    """The NVM image's file: read once, written atomically (temporary file, fsync, rename)."""

    #: least wall time between two writes while running [s]
    MIN_INTERVAL_S = 1.0

    def __init__(self, path: str) -> None:
        self.path = Path(path)
        self.writes = 0
        self._last_write = 0.0

    def load(self) -> bytes | None:
        """The stored image, None when there is none yet."""
        from ecu.errors import EcuError

        try:
            return self.path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise EcuError(f"cannot read --nvm {str(self.path)!r}: {exc.strerror or exc}") from None

    def save(self, data: bytes) -> None:
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)  # a reader (or a crash) never sees half an image
        self.writes += 1
        self._last_write = time.monotonic()

    def save_if_changed(self, server, *, force: bool = False) -> None:
        """Write the server's image if it changed (rate-limited unless ``force``)."""
        if not force and time.monotonic() - self._last_write < self.MIN_INTERVAL_S:
            return
        if server.take_nvm_change() or force:
            self.save(server.nvm_image())


def _classifier(config, tables, confirm_margin: float | None, kernels: str = "pure"):
    """The app's classifier; with ``confirm_margin`` (a written calibration) in its settings;
    on the resolved ``kernels`` (:mod:`ecu.kernels`)."""
    import dataclasses

    from ecu.app import build_classifier, classifier_config_for
    from ecu.classifier.classifiers import RoadClassifierQ

    if confirm_margin is None:
        return build_classifier(config, tables, kernels)

    def one(sensor: str):
        cfg = dataclasses.replace(classifier_config_for(tables, sensor), confirm_margin=confirm_margin)
        return RoadClassifierQ(cfg, tables, kernels)

    if config.classifier_sensor == "fused":
        from ecu.classifier.fused import FusedClassifier

        return FusedClassifier(one("axle"), one("body"))
    return one(config.classifier_sensor)


def build_app(args: argparse.Namespace, nvm: bytes | None = None):
    """The ECU app from ``--config``, ``--tables`` (defaults: packaged), ``--kernels``
    (default auto) and an NVM image."""
    import dataclasses

    from ecu.app import EcuApp, default_diagnostics
    from ecu.classifier.tables import load_transfer_tables
    from ecu.config import EcuConfig, load_ecu_config
    from ecu.diag.diagnostics import build_diagnostics
    from ecu.kernels import resolve_for

    config = load_ecu_config(args.config) if args.config else EcuConfig()
    tables = load_transfer_tables(args.tables)
    choice = getattr(args, "kernels", None) or "auto"
    kernels = resolve_for(choice, config)
    classifier = _classifier(config, tables, None, kernels)
    defaults = default_diagnostics(config, classifier).server.calibration
    diag = build_diagnostics(defaults, nvm=nvm)
    server = diag.server
    if server.calibration_written:  # a tester's calibration wins over the configuration's
        cal = server.calibration
        config = dataclasses.replace(config, beta_by_level=cal.beta_by_level())
        if cal.confirm_margin_q6 != defaults.confirm_margin_q6:
            classifier = _classifier(config, tables, cal.confirm_margin, kernels)
    key = None
    if getattr(args, "secoc_key", None):
        from dbc.secoc import load_key

        key = load_key(args.secoc_key)
    return EcuApp(config, classifier=classifier, diag=diag, secoc_key=key, kernels=kernels)


def run(args: argparse.Namespace) -> int:
    from dbc.link.command import run_node
    from dbc.link.errors import OptionError
    from ecu.node import EcuNode

    for name, flag in (("peer_timeout_s", "--peer-timeout-s"), ("idle_exit_s", "--idle-exit-s"),
                       ("plant_gone_exit_s", "--exit-when-plant-gone")):
        v = getattr(args, name)
        if v is not None and not 0 < v < float("inf"):
            raise OptionError(f"{flag} must be > 0 and finite, got {v}")
    if args.max_cycles is not None and args.max_cycles < 1:
        raise OptionError(f"--max-cycles must be >= 1, got {args.max_cycles}")
    nvm = NvmFile(args.nvm) if args.nvm else None
    app = build_app(args, nvm.load() if nvm is not None else None)
    server = app.diag.server
    if not args.quiet:
        from dbc.link.command import say

        for note in server.nvm_notes if nvm is not None else ():
            say(f"ecu: {note}")
        if server.calibration_written:
            say(f"ecu: calibration written by a tester in use (checksum 0x{server.calibration.checksum():08X})")
    after_step = (lambda: nvm.save_if_changed(server)) if nvm is not None else None

    def make_node(bus, **link) -> EcuNode:
        return EcuNode(bus, app, mode=args.mode, cycle_ns=app.config.cycle_ns,
                       peer_timeout_s=args.peer_timeout_s, max_cycles=args.max_cycles,
                       idle_exit_s=args.idle_exit_s, plant_gone_exit_s=args.plant_gone_exit_s,
                       after_step=after_step, **link)

    def outputs(stats: dict) -> None:
        if nvm is not None:
            nvm.save_if_changed(server, force=True)

    def summary(stats: dict) -> list[str]:
        st = stats["timing_us"]["app_step"]
        return [f"ecu: {stats['steps']} steps ({stats['self_steps']} alone), app step mean {st.get('mean_us')} us "
                f"p99 {st.get('p99_us')} us; peer events {[e['event'] for e in stats['peer_events']]}"]

    return run_node(args, "ecu", make_node, ready=None if args.quiet else f"ready ({args.mode})",
                    summary=summary, outputs=outputs)[1]


if __name__ == "__main__":
    from dbc.link.command import node_main
    from ecu.errors import EcuError

    sys.exit(node_main("python -m ecu", DESCRIPTION, add_arguments, run, sys.argv[1:], expected=(EcuError,)))
