"""CAN adapters without the hardware: emulated at their edge, driven by python-can's real interfaces.

- :mod:`tools.adapters.lawicel`: the slcan (Lawicel) protocol of one adapter, pure (bytes
  from the host in, replies and frames out);
- :mod:`tools.adapters.slcan_pty`: that adapter on a pseudo-terminal, its CAN side a bus
  (the SIL hub by default), so ``-i slcan -c /dev/pts/N`` reaches the run's other nodes;
  unplug and replug it, or slow it to a UART's baud rate (``python -m tools.adapters.slcan_pty``);
- :mod:`tools.adapters.bridge`: frames both ways between two python-can buses (the hub and
  a second adapter on the same CAN wire as a node on its own adapter).
"""
