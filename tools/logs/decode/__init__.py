"""Fast decoding of CAN logs with a DBC into CSV (``cdc-sil decode``).

The candump ``-L`` reader, the signal extraction and the CSV formatting are vectorised with
numpy over chunks of the log, so no Python code runs per frame on that path; other formats
go through python-can's ``can.LogReader`` and the same extraction and formatting.
"""

from tools.logs.decode.bench import measure_decode_throughput, write_synthetic_log
from tools.logs.decode.decoder import DecodeStats, LogReadError, decode_log, stderr_progress

__all__ = ["DecodeStats", "LogReadError", "decode_log", "measure_decode_throughput",
           "stderr_progress", "write_synthetic_log"]
