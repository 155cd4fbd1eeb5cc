"""The ECU's road classifier: ISO 8608 level from one accelerometer (or two, fused)."""
