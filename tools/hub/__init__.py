"""The SIL hub: a socketcand raw-mode server on loopback (see :mod:`tools.hub.server`)."""

from tools.hub.errors import HubConfigError, HubError, NonLoopbackRefusedError
from tools.hub.server import DEFAULT_HOST, DEFAULT_PORT, Hub, HubLimits, check_bind_address
from tools.hub.stats import HubStats

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "Hub", "HubConfigError", "HubError", "HubLimits",
           "HubStats", "NonLoopbackRefusedError", "check_bind_address"]
