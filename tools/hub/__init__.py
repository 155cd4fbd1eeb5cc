"""The SIL hub: a socketcand raw-mode server on loopback."""
