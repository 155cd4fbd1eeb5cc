"""The SIL's processes, started one way: the hub, the bus logger, the ECU, the plant, the injector.

``cdc-sil run``, ``cdc-sil fuzz`` and the process-fault scenarios all start their processes
through a :class:`SilLauncher`: a :class:`tools.sil.processes.Supervisor` (own sessions,
parent-death signal, stop in order, never a leak) that knows each process's command line,
its readiness (the hub's port file, the nodes' ``NAME: ready`` line) and which of its stderr
lines are progress (``NAME: ...``). Every child runs ``python -P -m MODULE``: the current
directory must not shadow modules in the children (a stray ``e2e.py`` would replace
autosar-e2e); the project root goes on ``PYTHONPATH`` instead (source checkouts).

Bus options of the clients are a list of command-line arguments (:func:`hub_bus` for a hub
started here, or the user's own, ``-i socketcan -c vcan0`` ...), passed on unchanged, except
that a client of a hub this launcher started gets that hub's per-run token file
(``--bus-kwargs token_file=...``): the hub keeps reserved slots for its holders.
"""

from __future__ import annotations

import atexit
import secrets
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Iterable, Sequence

from tools.errors import CliError
from tools.sil.processes import Child, Supervisor

#: the hub this launcher starts listens here (the hub binds loopback only)
HUB_HOST = "127.0.0.1"


def python_module(module: str, *args: str, with_mf4: bool = False) -> list[str]:
    """``python -P -m MODULE ARGS...`` with this interpreter (see the module docstring),
    started through :mod:`tools.sil.child`, which keeps python-can's eager MF4 import
    (asammdf, pandas) out of the child unless ``with_mf4``."""
    lean = [] if not with_mf4 else ["--with-mf4"]
    return [sys.executable, "-P", "-m", "tools.sil.child", *lean, module, *args]


def runs_module(cmdline: str, module: str) -> bool:
    """True if the command line ``cmdline`` (words separated by spaces, as /proc gives it) is a
    child :func:`python_module` started for ``module`` (directly with ``-m``, or through
    :mod:`tools.sil.child`)."""
    words = cmdline.split()
    if "-m" not in words:
        return False
    rest = words[words.index("-m") + 1:]
    if rest[:1] == ["tools.sil.child"]:
        rest = [w for w in rest[1:] if w != "--with-mf4"][:1]
    return rest[:1] == [module]


def hub_bus(port: int) -> list[str]:
    """The bus options of a client of the hub on ``port`` of this machine."""
    return ["--hub", f"{HUB_HOST}:{port}"]


def read_hub_port(port_file: Path) -> int:
    """The port a hub wrote to its ``--port-file`` (its last word; ``HOST:PORT`` is read too)."""
    return int(Path(port_file).read_text().split()[-1].rsplit(":", 1)[-1])


def _opt(flag: str, value) -> list[str]:
    """``[flag, str(value)]``, nothing for None; floats as ``repr`` so they round-trip exactly."""
    if value is None:
        return []
    return [flag, repr(value) if isinstance(value, float) else str(value)]


def _new_token_file() -> Path | None:
    """A new random hub token in a private directory (0700, removed at exit), or None if the
    path would not survive python-can's ``--bus-kwargs`` (it takes no spaces)."""
    folder = Path(tempfile.mkdtemp(prefix="cdcsil-hub-"))
    atexit.register(shutil.rmtree, folder, True)
    path = folder / "token"
    if any(ch.isspace() for ch in str(path)):
        return None
    path.write_text(secrets.token_hex(16) + "\n", encoding="ascii")
    path.chmod(0o600)
    return path


class SilLauncher(Supervisor):
    """A :class:`~tools.sil.processes.Supervisor` that starts the SIL's own processes.

    Each ``start_*`` returns the :class:`~tools.sil.processes.Child` at once; with
    ``wait_s`` it first waits that long for the child to be ready (else :class:`CliError`).
    ``relay=True`` sends the child's ``NAME: ...`` stderr lines to the progress callback.
    """

    def __init__(self, log_dir: Path, progress=None) -> None:
        super().__init__(log_dir, progress=progress)
        self._hub_ports: dict[int, int] = {}  # id(child) -> the fixed port it was started on
        self._hub_tokens: dict[int, Path] = {}  # id(child) -> its token file
        self._port_tokens: dict[int, Path] = {}  # port of a hub started here -> its token file

    def start_hub(self, name: str = "hub", *, port: int = 0, port_file: Path | None = None,
                  stats_file: Path | None = None, cpus: Iterable[int] | None = None,
                  wait_s: float | None = None) -> Child:
        """The SIL hub (``python -m tools.hub``); ready once it wrote ``port_file``.

        Without a port file, :meth:`wait_hub` probes ``port`` instead.
        """
        token_file = _new_token_file()
        cmd = python_module("tools.hub", "--port", str(port)) + _opt("--port-file", port_file) \
            + _opt("--stats-file", stats_file) + _opt("--token-file", token_file)
        c = self.start(name, cmd, ready_file=port_file, cpus=cpus)
        if port:
            self._hub_ports[id(c)] = port
            if token_file is not None:
                self._port_tokens[port] = token_file
        if token_file is not None:
            self._hub_tokens[id(c)] = token_file
        if wait_s is not None:
            self.wait_hub(c, wait_s)
        return c

    def hub_token_file(self, port: int) -> Path | None:
        """The token file of the hub started here on ``port`` (None: none, or not started here)."""
        return self._port_tokens.get(port)

    def wait_hub(self, c: Child, timeout_s: float) -> int:
        """Wait until the hub ``c`` listens; its port."""
        if c.ready_file is not None:
            self.wait_ready(c, timeout_s)
            port = read_hub_port(c.ready_file)
            if id(c) in self._hub_tokens:
                self._port_tokens[port] = self._hub_tokens[id(c)]
            return port
        port = self._hub_ports.get(id(c))
        if port is None:
            raise CliError(f"{c.name}: a hub on an ephemeral port needs a port file to be read from")
        from dbc.link.options import wait_for_hub

        wait_for_hub(HUB_HOST, port, timeout_s)
        return port

    def start_logger(self, name: str = "logger", *, log_file: Path, bus: Sequence[str],
                     stats_file: Path | None = None, lockstep: bool = False, nice: int | None = None,
                     relay: bool = False, cpus: Iterable[int] | None = None,
                     wait_s: float | None = None, options: Sequence[str] = ()) -> Child:
        """The bus logger (``python -m tools.sil.logger``, :mod:`tools.sil.logger`); ``options``:
        more of its options (``--epoch-s``, ``--direction``)."""
        cmd = python_module("tools.sil.logger", "--out", str(log_file), with_mf4=Path(log_file).suffix.lower() == ".mf4") + _opt("--stats-file", stats_file) \
            + _opt("--nice", nice) + (["--lockstep"] if lockstep else []) + list(options) + self._bus(bus)
        return self._node(name, "logger", cmd, relay, cpus, wait_s)

    def start_ecu(self, name: str = "ecu", *, bus: Sequence[str], mode: str = "lockstep",
                  stats_file: Path | None = None, peer_timeout_s: float | None = None,
                  config: str | None = None, tables: str | None = None, rt_priority: int | None = None,
                  relay: bool = False, cpus: Iterable[int] | None = None,
                  wait_s: float | None = None, nvm_file: Path | None = None,
                  secoc_key: str | None = None, kernels: str | None = None) -> Child:
        """The ECU node (``python -m ecu``, the options of ``cdc-sil ecu``)."""
        cmd = python_module("ecu", "--mode", mode) + _opt("--stats-file", stats_file) \
            + _opt("--peer-timeout-s", peer_timeout_s) + _opt("--config", config) + _opt("--tables", tables) \
            + _opt("--rt-priority", rt_priority) + _opt("--nvm", nvm_file) + _opt("--secoc-key", secoc_key) \
            + _opt("--kernels", kernels) + self._bus(bus)
        return self._node(name, "ecu", cmd, relay, cpus, wait_s)

    def start_plant(self, name: str = "plant", *, bus: Sequence[str], seed: int | None = None,
                    mode: str | None = None, duration_s: float | None = None, progress: str | None = None,
                    stats_file: Path | None = None, trace_file: Path | None = None,
                    scenario: str | None = None, lockstep_timeout_s: float | None = None,
                    rt_priority: int | None = None, relay: bool = False,
                    cpus: Iterable[int] | None = None, wait_s: float | None = None,
                    secoc_key: str | None = None, frame_faults: Path | None = None,
                    kernels: str | None = None, start_after: Path | None = None) -> Child:
        """The plant node (``python -m plant``, the options of ``cdc-sil plant``)."""
        cmd = python_module("plant") + _opt("--seed", seed) + _opt("--mode", mode) \
            + _opt("--duration-s", duration_s) + _opt("--progress", progress) \
            + _opt("--stats-file", stats_file) + _opt("--trace-file", trace_file) \
            + _opt("--scenario", scenario) + _opt("--lockstep-timeout-s", lockstep_timeout_s) \
            + _opt("--rt-priority", rt_priority) + _opt("--secoc-key", secoc_key) \
            + _opt("--frame-faults", frame_faults) + _opt("--kernels", kernels) \
            + _opt("--start-after", start_after) + self._bus(bus)
        return self._node(name, "plant", cmd, relay, cpus, wait_s)

    def start_injector(self, name: str = "injector", *, bus: Sequence[str], schedule: Path, seed: int,
                       stats_file: Path | None = None, relay: bool = False,
                       wait_s: float | None = None) -> Child:
        """The fault injector (``python -m tools.faults.injector``)."""
        cmd = python_module("tools.faults.injector", "--schedule", str(schedule), "--seed", str(seed)) \
            + _opt("--stats-file", stats_file) + self._bus(bus)
        return self._node(name, "injector", cmd, relay, None, wait_s)

    def _bus(self, bus: Sequence[str]) -> list[str]:
        """``bus``, plus the token file when it is :func:`hub_bus` of a hub started here."""
        bus = list(bus)
        if len(bus) == 2 and bus[0] == "--hub":
            host, _, port = bus[1].rpartition(":")
            token_file = self._port_tokens.get(int(port)) if host == HUB_HOST and port.isdigit() else None
            if token_file is not None:
                bus += ["--bus-kwargs", f"token_file={token_file}"]
        return bus

    def start_slcan_emulator(self, name: str = "slcan", *, bus: Sequence[str], ready_file: Path,
                             link: Path | None = None, stats_file: Path | None = None,
                             uart_baud: int | None = None, wait_s: float | None = None) -> Child:
        """An emulated slcan adapter on a pty bridged to ``bus`` (:mod:`tools.adapters.slcan_pty`);
        ready once it wrote the port's path (``link``, or the pty) to ``ready_file``."""
        cmd = python_module("tools.adapters.slcan_pty", "--ready-file", str(ready_file)) + _opt("--link", link) \
            + _opt("--stats-file", stats_file) + _opt("--uart-baud", uart_baud) + self._bus(bus)
        c = self.start(name, cmd, ready_file=ready_file)
        if wait_s is not None:
            self.wait_ready(c, wait_s)
        return c

    def start_bridge(self, name: str = "bridge", *, bus: Sequence[str], to: Sequence[str],
                     stats_file: Path | None = None, relay: bool = False, wait_s: float | None = None) -> Child:
        """A bridge forwarding frames between ``bus`` and ``to`` (:mod:`tools.adapters.bridge`)."""
        import shlex

        # --to=VALUE: the value starts with "-i", which argparse would take for an option
        cmd = python_module("tools.adapters.bridge", f"--to={shlex.join(to)}") + _opt("--stats-file", stats_file) \
            + self._bus(bus)
        return self._node(name, "bridge", cmd, relay, None, wait_s)

    def _node(self, name: str, role: str, cmd: list[str], relay: bool, cpus, wait_s: float | None) -> Child:
        c = self.start(name, cmd, ready_text=f"{role}: ready", relay_prefix=f"{role}: " if relay else None,
                       cpus=cpus)
        if wait_s is not None:
            self.wait_ready(c, wait_s)
        return c
