"""The node runtime: what the plant and ECU nodes (and the run's logger and injector) share.

One concept per module:

- :mod:`dbc.link.bus`: :class:`~dbc.link.bus.SocketcandRawBus`, a python-can bus speaking
  socketcand raw mode (the SIL hub, or a real socketcand daemon), registered as python-can's
  interface ``cdcsil``; :mod:`dbc.link.wire` is its wire format;
- :mod:`dbc.link.options`: python-can's bus options plus ``--hub``, the SIL hub as default bus;
- :mod:`dbc.link.link`: :class:`~dbc.link.link.BusLink`, loss detection, reconnection and the
  resume grace;
- :mod:`dbc.link.sender`: :class:`~dbc.link.sender.FrameSender`, app frames onto a bus;
  :mod:`dbc.link.frames`: received messages into app frames;
- :mod:`dbc.link.node`: :class:`~dbc.link.node.NodeBase`, the common part of the two nodes;
  :mod:`dbc.link.command`: the node commands' run wrapper and error policy;
- :mod:`dbc.link.stop` (signals), :mod:`dbc.link.timings` (timing statistics),
  :mod:`dbc.link.stats` (stats output), :mod:`dbc.link.realtime` (SCHED_FIFO),
  :mod:`dbc.link.events` (event announcer), :mod:`dbc.link.progress` (progress lines),
  :mod:`dbc.link.lograte` (rate-limited logging of swallowed faults).

The rest of :mod:`dbc` (matrix, codecs, E2E) never imports this package, and the pure core
and app modules of ``plant/`` and ``ecu/`` never do either: only their ``node.py`` and
``__main__.py``. Nothing here is imported by ``import dbc.link`` itself, so a command's
``--help`` stays cheap.
"""
