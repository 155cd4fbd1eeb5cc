"""ECU diagnostics, pure: ISO-TP transport, UDS server, fault memory (DTCs), NVM image, SecurityAccess.

One concept per module: :mod:`~ecu.diag.transport` (ISO 15765-2), :mod:`~ecu.diag.server`
(ISO 14229-1 dispatch, sessions, negative responses), :mod:`~ecu.diag.dtc` (status bits,
confirmation, snapshot), :mod:`~ecu.diag.monitors` (app faults -> test results),
:mod:`~ecu.diag.dids` (data identifiers and routines), :mod:`~ecu.diag.calibration`,
:mod:`~ecu.diag.security`, :mod:`~ecu.diag.nvm` (image bytes in and out; the node owns the
file) and :mod:`~ecu.diag.diagnostics` (the port the app holds). Nothing here reads a
clock, a bus or a file: time is ``t_ns`` passed in. See docs/design.md#diagnostics.
"""
