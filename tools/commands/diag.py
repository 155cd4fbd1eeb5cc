"""``cdc-sil diag``: a UDS tester (udsoncan over can-isotp) for the ECU on any bus."""

from __future__ import annotations

import argparse
import sys

HELP = "UDS tester for the ECU: read/clear DTCs, read/write DIDs, reset, unlock, session, routines"
DESCRIPTION = (
    "Talk to the ECU's diagnostic port (UDS over ISO-TP on the DBC's TESTER_DiagReqPhys / "
    "ECU_DiagResp IDs) with udsoncan's client over can-isotp, on the SIL hub by default or on "
    "any python-can bus. A negative response prints one line with the NRC's name and exits 1, "
    "and so do no response within --timeout-s and a failed self-test; bad options and bus "
    "errors exit 2. 'write' "
    "and the classifier-reset routine switch to the extended session and unlock (seed and key) "
    "first. DIDs by name (see 'read --help') or as hex (0xF195).")

_WHAT = {
    "read-dtc": "list the DTCs whose status matches --mask (default 2F: failed since the last clear)",
    "clear": "ClearDiagnosticInformation (all DTCs, or --dtc CODE)",
    "read": "ReadDataByIdentifier",
    "write": "WriteDataByIdentifier of a calibration value (extended session, unlocked)",
    "reset": "ECUReset (hard; --soft for a soft reset)",
    "unlock": "extended session and SecurityAccess level 1 (shows that the key is accepted)",
    "session": "DiagnosticSessionControl",
    "routine": "RoutineControl: classifier-reset or self-test",
}


def _did(text: str) -> int:
    from tools.diag.tester import DID_NAMES

    if text in DID_NAMES:
        return DID_NAMES[text]
    try:
        v = int(text, 16) if text.lower().startswith("0x") else None
    except ValueError:
        v = None
    if v is None or not 0 <= v <= 0xFFFF:
        raise argparse.ArgumentTypeError(f"unknown DID {text!r}: one of {', '.join(DID_NAMES)} or hex (0x0101)")
    return v


def _hex24(text: str) -> int:
    try:
        v = int(text, 16)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a 24-bit hex DTC like C11087, got {text!r}") from None
    if not 0 <= v <= 0xFFFFFF:
        raise argparse.ArgumentTypeError(f"expected a 24-bit hex DTC, got {text!r}")
    return v


def _mask(text: str) -> int:
    try:
        v = int(text, 16)
    except ValueError:
        v = -1
    if not 0 <= v <= 0xFF:
        raise argparse.ArgumentTypeError(f"expected a status mask 00..FF (hex), got {text!r}")
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dbc.link.options import add_bus_arguments
    from tools.diag.tester import DID_NAMES

    parser.add_argument("--timeout-s", type=float, default=2.0, metavar="S",
                        help="wait this long for each response (default 2)")
    add_bus_arguments(parser)
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    p = sub.add_parser("read-dtc", help=_WHAT["read-dtc"], description=_WHAT["read-dtc"])
    p.add_argument("--mask", type=_mask, default=0x2F, metavar="HEX",
                   help="status mask (default 2F; FF = every DTC, 08 = confirmed, 04 = pending, "
                        "01 = failing now)")
    p.add_argument("--snapshot", action="store_true", help="also read each DTC's snapshot record")
    p = sub.add_parser("clear", help=_WHAT["clear"], description=_WHAT["clear"])
    p.add_argument("--dtc", type=_hex24, default=0xFFFFFF, metavar="CODE", help="one DTC (hex, e.g. C11087)")
    p = sub.add_parser("read", help=_WHAT["read"], description=_WHAT["read"] + ". DIDs: " + ", ".join(
        f"{n} (0x{d:04X})" for n, d in DID_NAMES.items()))
    p.add_argument("dids", nargs="+", type=_did, metavar="DID")
    p = sub.add_parser("write", help=_WHAT["write"], description=_WHAT["write"] + ": beta-table takes 8 "
                       "comma-separated betas 0..1 (levels A..H), confirm-margin one number in decade^2.")
    p.add_argument("did", choices=("beta-table", "confirm-margin"))
    p.add_argument("value")
    p = sub.add_parser("reset", help=_WHAT["reset"], description=_WHAT["reset"])
    p.add_argument("--soft", action="store_true")
    sub.add_parser("unlock", help=_WHAT["unlock"], description=_WHAT["unlock"])
    p = sub.add_parser("session", help=_WHAT["session"], description=_WHAT["session"])
    p.add_argument("name", choices=("default", "extended", "programming"))
    p = sub.add_parser("routine", help=_WHAT["routine"], description=_WHAT["routine"])
    p.add_argument("name", choices=("classifier-reset", "self-test"))


def _write_value(name: str, text: str):
    from ecu.diag.calibration import BETA_ONE_Q15, MARGIN_MAX_Q6
    from tools.errors import UsageError

    try:
        nums = [float(x) for x in text.split(",")]
    except ValueError:
        raise UsageError(f"write {name}: expected numbers, got {text!r}") from None
    if name == "beta-table":
        if len(nums) != 8 or not all(0.0 <= b <= 1.0 for b in nums):
            raise UsageError(f"write beta-table: expected 8 betas in [0, 1], got {text!r}")
        return tuple(int(round(b * BETA_ONE_Q15)) for b in nums)
    if len(nums) != 1 or not 0.0 <= nums[0] <= MARGIN_MAX_Q6 / 64:
        raise UsageError(f"write confirm-margin: expected one number in [0, {MARGIN_MAX_Q6 / 64:g}], got {text!r}")
    return int(round(nums[0] * 64))


def _check_before_bus(args: argparse.Namespace) -> None:
    """Refuse what the tester cannot send, before the bus is opened."""
    from tools.diag.tester import DID_NAMES
    from tools.errors import UsageError

    if args.action == "read":
        unknown = [d for d in args.dids if d not in DID_NAMES.values()]
        if unknown and len(args.dids) > 1:
            raise UsageError(f"read DID 0x{unknown[0]:04X} alone: its length is not known here")
    elif args.action == "write":
        _write_value(args.did, args.value)


def _unlock(client) -> None:
    client.change_session(3)
    client.unlock_security_access(1)


def do_action(client, args: argparse.Namespace, out=sys.stdout) -> int:
    """Run the action on a connected udsoncan client; 1 for a failed self-test, else 0.

    Raises udsoncan's exceptions (negative response, timeout).
    """
    from ecu.diag import dids as D
    from tools.diag.format import did_text, dtc_line
    from tools.diag.tester import DID_NAMES, add_raw_did

    a = args.action
    if a == "read-dtc":
        dtcs = client.get_dtc_by_status_mask(args.mask).service_data.dtcs
        if not dtcs:
            print(f"no DTC matches status mask 0x{args.mask:02X}", file=out)
        for dtc in dtcs:
            print(dtc_line(dtc.id, dtc.status.get_byte_as_int()), file=out)
            if args.snapshot:
                snaps = client.get_dtc_snapshot_by_dtc_number(dtc.id, record_number=1).service_data.dtcs
                for s in (snaps[0].snapshots if snaps else []):
                    print(f"    snapshot {s.record_number}: 0x{s.did:04X} {did_text(s.did, s.data)}", file=out)
    elif a == "clear":
        client.clear_dtc(args.dtc)
        print("cleared " + ("all DTCs" if args.dtc == 0xFFFFFF else f"DTC {args.dtc:06X}"), file=out)
    elif a == "read":
        for did in args.dids:
            if did not in DID_NAMES.values():
                add_raw_did(client, did)
        values = client.read_data_by_identifier(args.dids).service_data.values
        names = {d: n for n, d in DID_NAMES.items()}
        for did in args.dids:
            print(f"0x{did:04X} {names.get(did, ''):<15} {did_text(did, values[did])}", file=out)
    elif a == "write":
        value = _write_value(args.did, args.value)
        _unlock(client)
        did = DID_NAMES[args.did]
        client.write_data_by_identifier(did, value)
        print(f"wrote {args.did}: {did_text(did, value)} (applied at the next ECU reset)", file=out)
    elif a == "reset":
        client.ecu_reset(3 if args.soft else 1)
        print("ECU reset", file=out)
    elif a == "unlock":
        _unlock(client)
        print("unlocked (extended session, security level 1)", file=out)
    elif a == "session":
        client.change_session({"default": 1, "programming": 2, "extended": 3}[args.name])
        print(f"session {args.name}", file=out)
    elif a == "routine":
        if args.name == "classifier-reset":
            _unlock(client)
            client.start_routine(D.RID_CLASSIFIER_RESET)
            print("classifier reset", file=out)
        else:
            client.change_session(3)
            r = client.start_routine(D.RID_SELF_TEST).service_data.routine_status_record
            bits = r[0] if r else 0
            names = ["calibration checksum wrong", "axle frame missing", "body frame missing",
                     "speed frame missing", "failsafe active"]
            failed = [n for k, n in enumerate(names) if bits >> k & 1]
            print("self-test passed" if not failed else "self-test failed: " + ", ".join(failed), file=out)
            return 1 if failed else 0
    return 0


def run(args: argparse.Namespace) -> int:
    import logging

    import udsoncan.exceptions as ux

    from dbc.link.options import open_bus, quiet_socketcand_logger
    from tools.diag.tester import open_client
    from tools.errors import UsageError

    if not args.timeout_s > 0:
        raise UsageError(f"--timeout-s must be > 0, got {args.timeout_s}")
    _check_before_bus(args)
    quiet_socketcand_logger()
    logging.getLogger("UdsClient").setLevel(logging.CRITICAL)  # its errors become our one line
    logging.getLogger("isotp").setLevel(logging.CRITICAL)
    bus = open_bus(args)
    try:
        with open_client(bus, timeout_s=args.timeout_s) as client:
            try:
                return do_action(client, args)
            except ux.ConfigError as e:
                raise UsageError(str(e)) from None
            except ux.NegativeResponseException as e:
                r = e.response
                print(f"cdc-sil diag: {r.service.get_name()} refused: {r.code_name} (NRC 0x{r.code:02X})",
                      file=sys.stderr)
                return 1
            except ux.TimeoutException:
                print(f"cdc-sil diag: no response from the ECU within {args.timeout_s:g} s", file=sys.stderr)
                return 1
            except (ux.InvalidResponseException, ux.UnexpectedResponseException) as e:
                print(f"cdc-sil diag: bad response from the ECU: {e}", file=sys.stderr)
                return 1
    finally:
        bus.shutdown()
