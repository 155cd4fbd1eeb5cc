"""Build-time calibration of the ECU from the plant model (``cdc-sil calibrate``).

Never part of the ECU: these modules import :mod:`plant`, which the ECU must not.
"""
