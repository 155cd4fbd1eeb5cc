"""The CAN matrix (suspension.dbc), its loader, codec helpers, E2E protection and bus load."""
