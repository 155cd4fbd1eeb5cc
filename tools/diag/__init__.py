"""The tester in the box: a udsoncan client over can-isotp for the ECU's diagnostic port.

:mod:`tools.diag.tester` opens the client on any python-can bus (what ``cdc-sil diag`` and
the SIL tests use); :mod:`tools.diag.format` turns DID values and DTCs into text.
"""
