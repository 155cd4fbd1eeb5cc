"""The driver each python-can interface needs, and one line naming it when it is missing.

python-can loads an interface's vendor library or Python package when the bus is opened; a
missing one ends in whatever that module does: ``-i kvaser`` without Kvaser's CANlib raises
a ``NameError``, ``-i pcan`` an ``OSError``, ``-i slcan`` says "the serial module is not
installed", several print warnings on import first. :func:`missing_driver` turns such a
failure into one line that names what to install; :func:`quiet_driver_warnings` holds the
import-time warnings back while the bus opens (they are shown again if it opens, and the one
line replaces them if it does not).
"""

from __future__ import annotations

import contextlib
import errno
import logging
from typing import Iterator

#: interface -> what it needs (drivers and Python packages; ``pip install 'cdc-sil[EXTRA]'``
#: brings the Python part where an extra exists)
DRIVERS: dict[str, str] = {
    "slcan": "pyserial (pip install 'cdc-sil[serial]')",
    "cdcsil_slcan": "pyserial (pip install 'cdc-sil[serial]')",
    "serial": "pyserial (pip install 'cdc-sil[serial]')",
    "robotell": "pyserial (pip install 'cdc-sil[serial]')",
    "seeedstudio": "pyserial (pip install 'cdc-sil[serial]')",
    "kvaser": "Kvaser's CANlib (libcanlib.so from Kvaser's linuxcan driver package; on Windows the Kvaser drivers)",
    "pcan": "PEAK's PCAN-Basic library (libpcanbasic.so from PEAK's Linux package or PCANBasic.dll; "
            "pip install 'cdc-sil[pcan]' adds uptime for wall-clock stamps)",
    "vector": "Vector's XL Driver Library (vxlapi64.dll, Windows only)",
    "gs_usb": "the gs_usb package and libusb (pip install 'cdc-sil[gs-usb]'; candleLight/CANable firmware)",
    "neovi": "python-ics and Intrepid's libicsneo (pip install 'cdc-sil[neovi]')",
    "canalystii": "the canalystii package (pip install 'cdc-sil[canalystii]')",
    "cantact": "the cantact package (pip install 'cdc-sil[cantact]')",
    "ixxat": "HMS IXXAT's VCI driver (Windows; vcinpl2 on Linux)",
    "nixnet": "NI-XNET (Windows only)",
    "nican": "NI-CAN (Windows only, 32-bit Python)",
    "systec": "SYS TEC's USB-CANmodul driver (Windows only)",
    "etas": "ETAS BOA (Windows only)",
    "usb2can": "8devices' usb2can driver and pywin32 (Windows only)",
    "iscan": "the IS-CAN driver (iscandrv)",
    "neousys": "Neousys' WDT_DIO driver",
    "udp_multicast": "msgpack (pip install 'cdc-sil[multicast]')",
    "socketcan": "Linux SocketCAN (AF_CAN in the kernel, and a can or vcan interface)",
}

#: exception types python-can's interface modules raise (or leak) when their driver is missing
_MISSING = (ImportError, NameError, AttributeError)


def missing_driver(interface: str, exc: BaseException) -> str | None:
    """One line naming the driver ``interface`` lacks, if ``exc`` says it is missing; else None.

    Parameters
    ----------
    interface : str
        The python-can interface name (``-i``).
    exc : BaseException
        What opening the bus raised (python-can's own error, or the cause under it).
    """
    import can

    text = " ".join(str(exc).split()) or type(exc).__name__
    is_missing = isinstance(exc, (_MISSING, can.CanInterfaceNotImplementedError))
    if isinstance(exc, OSError) and not isinstance(exc, can.CanError):
        if interface == "socketcan" and exc.errno in (errno.EAFNOSUPPORT, errno.EPROTONOSUPPORT):
            return ("-i socketcan needs Linux SocketCAN, which this kernel or container does not offer "
                    f"(no AF_CAN: {text}); use the SIL hub (no bus options) or a machine with the can/vcan modules")
        is_missing = exc.errno is None and any(w in text.lower() for w in ("librar", "driver", "dll", ".so"))
    if not is_missing:
        return None
    need = DRIVERS.get(interface, "its driver or Python package")
    return f"-i {interface} needs {need}, which is not installed here (python-can: {type(exc).__name__}: {text})"


@contextlib.contextmanager
def quiet_driver_warnings() -> Iterator[list[logging.LogRecord]]:
    """Hold back python-can's log records while a bus opens (import-time driver warnings).

    Yields the list they collect in. On a normal exit they are handed to their loggers as if
    they had just been logged; on an exception they are dropped (the caller reports the
    failure in one line).
    """
    root = logging.getLogger("can")
    held: list[logging.LogRecord] = []

    class _Hold(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            held.append(record)

    handler = _Hold(logging.WARNING)
    propagate = root.propagate
    root.addHandler(handler)
    root.propagate = False
    try:
        yield held
    except BaseException:
        held.clear()
        raise
    finally:
        root.removeHandler(handler)
        root.propagate = propagate
    for rec in held:
        logging.getLogger(rec.name).handle(rec)
