"""CAN logs: reading them, replaying them through the ECU, decoding them to CSV.

``paths`` checks that a path is a readable log; ``candump`` is the one reader of candump
``-L`` text (vectorised, into :class:`tools.logs.blocks.FrameBlock`); ``replay`` runs the ECU
app over a log (``cdc-sil replay``); ``decode`` turns a log into CSV with the DBC
(``cdc-sil decode``).
"""
