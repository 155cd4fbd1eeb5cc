"""``cdc-sil budget``: the ECU's RAM and ROM in bytes and its integer operations, per component.

Bytes are counted as a C port on a Cortex-M would lay them out (int32 state = 4 bytes,
int16 tables = 2 bytes, ...), from the sizes of the actual objects and configurations, not
from Python's memory use.

Operations:

- **control cycle** (velocity estimator, hybrid law, inverse map, limits, failsafe):
  *measured* by running :class:`ecu.controller.HybridControllerQ` on plant-like raw inputs
  whose integers count every arithmetic, shift, logic and compare operation they take part
  in (:class:`CountingInt`); reported as the mean and the maximum over the cycles run.
- **app** (E2E checks, decode, encode of one cycle's frames): counted from the algorithm
  (CRC-8 by table: one lookup and one XOR per byte over data ID + payload).
- **classifier** (per hop and per full window): counted from the algorithm and the
  configuration (FIR multiply-accumulates, Hann taper, CMSIS radix-2 real FFT butterflies,
  power, Welch average, log2, two passes of H subtraction, least squares and ISO costs);
  the numpy/CMSIS kernels cannot be instrumented from Python.

Targets: 32 KiB RAM and 64 KiB ROM in total; exit status 1 if either is exceeded.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field
from typing import Any

HELP = "ECU memory budget (RAM/ROM bytes per component) and integer operations; exit 1 over target"
DESCRIPTION = (
    "Print the ECU's RAM (state and buffers) and ROM (tables) in bytes per component and in "
    "total, as a C port would lay them out, and the integer operations per control cycle "
    "(measured with counting integers) and per classifier hop/window (counted from the "
    "algorithm). Exit status 1 if the totals exceed --ram-kib / --rom-kib (default 32 / 64)."
)

RAM_TARGET_BYTES = 32 * 1024
ROM_TARGET_BYTES = 64 * 1024
#: operation categories of :class:`CountingInt`
OP_KINDS = ("mul", "add", "shift", "div", "logic", "cmp")


# --------------------------------------------------------------------------- counting integers
class _Counts:
    def __init__(self) -> None:
        self.n = {k: 0 for k in OP_KINDS}

    def total(self) -> int:
        return sum(self.n.values())


_ACTIVE: list[_Counts] = []


class CountingInt(int):
    """An ``int`` that counts every operation it takes part in (while a counter is active).

    Results of arithmetic stay CountingInt, so a value's whole data flow through pure-Python
    integer code is counted; constants that only meet constants are not (a C compiler folds
    them). Comparisons count as ``cmp`` and return plain bools (branches are not counted).
    """

    __slots__ = ()


def _make(name: str, kind: str, wrap: bool = True):
    base = getattr(int, name)

    def op(self, *args):
        if _ACTIVE:
            _ACTIVE[-1].n[kind] += 1
        r = base(self, *args)
        if r is NotImplemented:
            return r
        return CountingInt(r) if wrap and type(r) is int else r

    op.__name__ = name
    return op


for _n, _k in (("__add__", "add"), ("__radd__", "add"), ("__sub__", "add"), ("__rsub__", "add"),
               ("__neg__", "add"), ("__abs__", "add"), ("__mul__", "mul"), ("__rmul__", "mul"),
               ("__floordiv__", "div"), ("__rfloordiv__", "div"), ("__mod__", "div"), ("__rmod__", "div"),
               ("__lshift__", "shift"), ("__rlshift__", "shift"), ("__rshift__", "shift"),
               ("__rrshift__", "shift"), ("__and__", "logic"), ("__rand__", "logic"), ("__or__", "logic"),
               ("__ror__", "logic"), ("__xor__", "logic"), ("__rxor__", "logic"), ("__invert__", "logic")):
    setattr(CountingInt, _n, _make(_n, _k))
for _n in ("__lt__", "__le__", "__gt__", "__ge__", "__eq__", "__ne__"):
    setattr(CountingInt, _n, _make(_n, "cmp", wrap=False))
CountingInt.__hash__ = int.__hash__  # type: ignore[method-assign]


# --------------------------------------------------------------------------- report
@dataclass
class Component:
    name: str
    ram: int
    rom: int
    detail: str = ""


@dataclass
class Budget:
    components: list[Component]
    control_ops: dict[str, Any]
    app_ops_per_cycle: int
    classifier_ops: dict[str, Any]
    notes: list[str] = field(default_factory=list)

    @property
    def ram(self) -> int:
        return sum(c.ram for c in self.components)

    @property
    def rom(self) -> int:
        return sum(c.rom for c in self.components)

    def as_dict(self) -> dict[str, Any]:
        return {"components": [c.__dict__ for c in self.components], "ram_bytes": self.ram,
                "rom_bytes": self.rom, "ram_target_bytes": RAM_TARGET_BYTES, "rom_target_bytes": ROM_TARGET_BYTES,
                "control_ops_per_cycle": self.control_ops, "app_ops_per_cycle": self.app_ops_per_cycle,
                "classifier_ops": self.classifier_ops, "notes": self.notes}


def control_cycle_ops(config, cycles: int = 400, seed: int = 1) -> dict[str, Any]:
    """Integer operations of one control cycle, measured with :class:`CountingInt`.

    The controller runs on band-limited random raw accelerations of plant-like size (axle
    ~4 m/s^2 with an 11 Hz component, body ~0.5 m/s^2 at 1.2 Hz) and a level that changes;
    the first 20 cycles (start-up) are not counted.
    """
    import numpy as np

    from ecu.controller import HybridControllerQ, SensorSampleQ
    from ecu.velocity_q31 import ACC_AXLE, ACC_BODY

    rng = np.random.default_rng(seed)
    t = np.arange(cycles) * config.cycle_s
    # raw integers: axle Q9.6, body Q5.10 (the DBC factors)
    ax = np.round((rng.standard_normal((cycles, 2)) * 2 + 4 * np.sin(2 * math.pi * 11 * t)[:, None])
                  * (1 << ACC_AXLE.frac_bits))
    bd = np.round((rng.standard_normal((cycles, 2)) * 0.2 + 0.5 * np.sin(2 * math.pi * 1.2 * t)[:, None])
                  * (1 << ACC_BODY.frac_bits))
    ctrl = HybridControllerQ(config)
    per_cycle = []
    for k in range(cycles):
        s = SensorSampleQ(*(CountingInt(int(v)) for v in (ax[k, 0], ax[k, 1], bd[k, 0], bd[k, 1])))
        c = _Counts()
        _ACTIVE.append(c)
        try:
            ctrl.step(CountingInt(k * config.cycle_ns), s, CountingInt(k // 100 % 8))
        finally:
            _ACTIVE.pop()
        if k >= 20:
            per_cycle.append(c)
    totals = [c.total() for c in per_cycle]
    worst = per_cycle[int(np.argmax(totals))]
    return {"mean": round(float(np.mean(totals)), 1), "max": int(max(totals)), "max_by_kind": dict(worst.n),
            "cycles_measured": len(per_cycle)}


def app_ops_per_cycle() -> int:
    """E2E + codec work of one 2 ms cycle, counted from the algorithm.

    Per received 8-byte frame: CRC-8 over 2 data-ID bytes + 7 payload bytes (one table
    lookup + one XOR per byte = 18), counter delta and window update (~12), decode of 5
    signals (shift + mask, sign extension for int16: ~14), range checks (~6): 50. Two
    such frames per cycle (axle, body), the 4-byte speed frame every 10th cycle (~30), and
    one 8-byte command encoded and protected (~40): 2*50 + 3 + 40.
    """
    return 2 * 50 + 3 + 40


def classifier_figures(ccfg, tables=None, name: str = "classifier",
                       shared_with: str | None = None) -> tuple[Component, dict[str, Any], list[str]]:
    """RAM, ROM and operation counts of the classifier for a :class:`ClassifierConfig`.

    The figures are the classifier's own accounting (:mod:`ecu.classifier.budget`).
    ``shared_with``: the name of a classifier of the same FFT length whose FFT scratch and
    CMSIS/log tables this one uses (:data:`SHARED_RAM`, :data:`SHARED_ROM`); they are then
    not counted again.
    """
    from ecu.classifier.budget import SHARED_RAM, SHARED_ROM, memory_bytes, operations

    mem = memory_bytes(ccfg, tables, shared=shared_with is not None)
    ram, rom = mem["ram_detail"], mem["rom_detail"]
    notes = [
        "classifier ROM counts N-specific CMSIS rfft tables; the stock CMSIS-DSP realCoefA/BQ31 "
        "arrays are 2 x 8192 q31 (64 KiB) and must be regenerated for N in a C build",
    ]
    extra = "" if shared_with is None else f"; shares {', '.join(SHARED_RAM + SHARED_ROM)} with {shared_with}"
    comp = Component(name, mem["ram"], mem["rom"],
                     "RAM " + ", ".join(f"{k} {v}" for k, v in ram.items())
                     + "; ROM " + ", ".join(f"{k} {v}" for k, v in rom.items()) + extra)
    return comp, operations(ccfg), notes


def _fused_figures(fcfg, tables) -> tuple[list[Component], dict[str, Any], list[str]]:
    """Axle and body classifiers (the body sharing the FFT scratch and tables) and the fusion."""
    from ecu.classifier.budget import FUSION_RAM_BYTES, FUSION_ROM_BYTES

    if fcfg.axle.fft_len != fcfg.body.fft_len:
        raise ValueError("the fused classifiers share one FFT: fft_len must be equal")
    ca, ops_a, notes = classifier_figures(fcfg.axle, tables, "classifier_axle")
    cb, ops_b, _n = classifier_figures(fcfg.body, tables, "classifier_body", shared_with="classifier_axle")
    cf = Component("classifier_fusion", FUSION_RAM_BYTES, FUSION_ROM_BYTES,
                   "latest output per sensor, confirmation state, counters; ISO line table")
    # staggered hops: at most one segment spectrum + evaluation per cycle, so the worst
    # cycle is the larger hop; per window both run
    ops = dict(ops_a)
    ops["per_hop"] = max(ops_a["per_hop"], ops_b["per_hop"])
    ops["per_window_at_50kmh"] = ops_a["per_window_at_50kmh"] + ops_b["per_window_at_50kmh"]
    ops["body"] = {k: ops_b[k] for k in ("per_segment", "per_evaluation", "per_hop", "segments_per_window_at_50kmh",
                                         "per_window_at_50kmh", "hop_cycles_at_50kmh", "fit_bins")}
    notes = notes + ["fused: the body classifier defers a hop that falls in a cycle in which the axle ran "
                     "one, so per_hop is the larger of the two and one FFT scratch serves both"]
    return [ca, cb, cf], ops, notes


def compute_budget(config=None, classifier_config=None, tables=None) -> Budget:
    """The whole ECU's budget for an :class:`EcuConfig` and a :class:`ClassifierConfig`."""
    from ecu.app import EcuApp
    from ecu.classifier.config import default_config
    from ecu.classifier.fused import FusionConfig, default_fusion_config
    from ecu.config import EcuConfig
    from ecu.controller import HybridControllerQ

    config = EcuConfig() if config is None else config
    if classifier_config is None:
        ccfg = default_fusion_config() if config.classifier_sensor == "fused" else \
            default_config(config.classifier_sensor)
    else:
        ccfg = classifier_config
    ctrl = HybridControllerQ(config)
    est = ctrl.estimator.memory_bytes()
    dmap = ctrl.damper_map.memory_bytes()
    whole = ctrl.memory_bytes()
    comps = [
        Component("velocity_estimator", est["ram"], est["rom"], "4 channels x (velocity + DC blocker) int32"),
        Component("damper_map", dmap["ram"], dmap["rom"], f"secant table {len(ctrl.damper_map.table_q30)} x int32"),
        Component("controller_logic", whole["ram"] - est["ram"] - dmap["ram"], whole["rom"] - est["rom"] - dmap["rom"],
                  "law, beta table, limits, failsafe state"),
        Component("app_io", *EcuApp.memory_bytes().values(), "3 E2E receivers, latest frames, fault counters"),
        *diag_components(),
    ]
    if isinstance(ccfg, FusionConfig):
        ccomps, cops, notes = _fused_figures(ccfg, tables)
        comps.extend(ccomps)
    else:
        ccomp, cops, notes = classifier_figures(ccfg, tables)
        comps.append(ccomp)
    return Budget(components=comps, control_ops=control_cycle_ops(config), app_ops_per_cycle=app_ops_per_cycle(),
                  classifier_ops=cops, notes=notes)


def diag_components() -> list[Component]:
    """The diagnostic server's rows: ISO-TP channels, fault memory, the rest of the server."""
    from ecu.diag.diagnostics import EcuDiagnostics, functional_config
    from ecu.diag.dtc import DTCS, DtcManager
    from ecu.diag.transport import IsoTpChannel, IsoTpConfig

    whole = EcuDiagnostics.memory_bytes()
    tp = IsoTpChannel.memory_bytes() + IsoTpChannel.memory_bytes(functional_config())
    dtc = DtcManager.memory_bytes()
    return [
        Component("diag_isotp", tp, 0, f"ISO-TP physical ({IsoTpConfig().rx_buffer_bytes} B receive buffer) "
                  "and functional (single frames) channels"),
        Component("diag_dtc", dtc["ram"], dtc["rom"], f"{len(DTCS)} DTCs: status, debounce, snapshot; DTC table"),
        Component("diag_server", whole["ram"] - tp - dtc["ram"], whole["rom"] - dtc["rom"],
                  "UDS response buffer, session/security, calibration copy, live data; DID/service tables"),
    ]


def format_budget(b: Budget) -> str:
    lines = [f"{'component':<20} {'RAM [B]':>9} {'ROM [B]':>9}  detail"]
    for c in b.components:
        lines.append(f"{c.name:<20} {c.ram:>9} {c.rom:>9}  {c.detail}")
    lines.append(f"{'total':<20} {b.ram:>9} {b.rom:>9}  targets {RAM_TARGET_BYTES} / {ROM_TARGET_BYTES}")
    co = b.control_ops
    lines.append("")
    lines.append(f"control cycle (measured over {co['cycles_measured']} cycles): mean {co['mean']} ops, "
                 f"max {co['max']} ops {co['max_by_kind']}")
    lines.append(f"app E2E/codec per cycle (counted): {b.app_ops_per_cycle} ops")
    k = b.classifier_ops
    lines.append(f"classifier (counted, N={k['fft_len']}, {k['fit_bins']} bins): per segment {k['per_segment']} ops "
                 f"{k['per_segment_by_stage']}, per evaluation {k['per_evaluation']}, per hop {k['per_hop']} "
                 f"(every {k['hop_cycles_at_50kmh']} cycles at 50 km/h), per window of "
                 f"{k['segments_per_window_at_50kmh']} segments {k['per_window_at_50kmh']}")
    for n in b.notes:
        lines.append(f"note: {n}")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="ECU.toml", default=None, help="ECU configuration variant (TOML)")
    parser.add_argument("--tables", metavar="TABLES.json", default=None,
                        help="transfer-function table file (default: the packaged one, if any)")
    parser.add_argument("--ram-kib", type=float, default=RAM_TARGET_BYTES / 1024, help="RAM target [KiB] (32)")
    parser.add_argument("--rom-kib", type=float, default=ROM_TARGET_BYTES / 1024, help="ROM target [KiB] (64)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")


def _tables_and_config(args, config):
    """The classifier configuration stored with the tables (if any) and the tables.

    "fused": a :class:`ecu.classifier.fused.FusionConfig` of the stored axle and body
    configurations.
    """
    from ecu.app import classifier_config_for
    from ecu.classifier.config import default_config
    from ecu.classifier.fused import FusionConfig, default_fusion_config
    from ecu.errors import CalibrationError
    from ecu.classifier.tables import load_transfer_tables

    fused = config.classifier_sensor == "fused"
    try:
        tables = load_transfer_tables(args.tables)
    except CalibrationError:
        if args.tables is not None:
            raise
        return None, default_fusion_config() if fused else default_config(config.classifier_sensor)
    if fused:
        return tables, FusionConfig(axle=classifier_config_for(tables, "axle"),
                                    body=classifier_config_for(tables, "body"))
    return tables, classifier_config_for(tables, config.classifier_sensor)


def run(args: argparse.Namespace) -> int:
    from ecu.config import EcuConfig, load_ecu_config
    from tools.errors import UsageError

    if args.ram_kib <= 0 or args.rom_kib <= 0:
        raise UsageError("--ram-kib and --rom-kib must be > 0")
    config = load_ecu_config(args.config) if args.config else EcuConfig()
    tables, ccfg = _tables_and_config(args, config)
    b = compute_budget(config, ccfg, tables)
    ram_lim, rom_lim = int(args.ram_kib * 1024), int(args.rom_kib * 1024)
    if args.json:
        print(json.dumps(b.as_dict(), indent=2))
    else:
        print(format_budget(b))
    bad = []
    if b.ram > ram_lim:
        bad.append(f"RAM {b.ram} B > {ram_lim} B")
    if b.rom > rom_lim:
        bad.append(f"ROM {b.rom} B > {rom_lim} B")
    if bad:
        print("FAIL: " + "; ".join(bad))
        return 1
    if not args.json:
        print(f"OK: RAM {b.ram} B <= {ram_lim} B, ROM {b.rom} B <= {rom_lim} B")
    return 0
