"""The node runtime: what the plant and ECU nodes (and the run's logger and injector) share.

- :mod:`dbc.link.bus`: :class:`~dbc.link.bus.SocketcandRawBus`, a python-can bus speaking
  socketcand raw mode (the SIL hub, or a real socketcand daemon), registered as python-can's
  interface ``cdcsil``; :mod:`dbc.link.wire` is its wire format;
- :mod:`dbc.link.lograte`: rate-limited logging of the faults the runtime survives.

The rest of :mod:`dbc` (matrix, codecs, E2E) never imports this package. Nothing here is
imported by ``import dbc.link`` itself, so a command's ``--help`` stays cheap.
"""
