"""``python -m tools.calibration.design_file``: write ecu/data/classifier_design.json.

scipy's designs of the classifier's ROM (:mod:`ecu.classifier.rom`): the anti-alias FIR taps
for every decimation factor 2..:data:`MAX_DECIMATION` at each FIR length of the packaged
configurations, and the Welch bias for 1..:data:`MAX_SEGMENTS` segments. The ECU reads them
at start-up instead of importing scipy; a design outside them is computed with scipy as
before. Run it after changing the design code; tests/unit/test_classifier_design_file.py
fails until the file matches a fresh design.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

#: decimation factors and segment counts covered (the packaged configurations use 2-5 and 10-16)
MAX_DECIMATION = 16
MAX_SEGMENTS = 32


def design_document() -> dict:
    """The file's content, designed with scipy now."""
    from ecu.classifier.config import default_config
    from ecu.classifier.rom import design_fir_q15_scipy, design_welch_log10_bias

    taps = sorted({default_config(s).fir_taps_per_decimation for s in ("axle", "body")})
    return {
        "about": "scipy's designs of the classifier ROM (python -m tools.calibration.design_file)",
        "fir_q15": {str(t): {str(d): list(design_fir_q15_scipy(d, t)) for d in range(2, MAX_DECIMATION + 1)}
                    for t in taps},
        "welch_log10_bias": {str(k): design_welch_log10_bias(k) for k in range(1, MAX_SEGMENTS + 1)},
    }


def default_path() -> Path:
    import ecu
    from ecu.classifier.rom import DESIGN_FILE

    return Path(ecu.__file__).resolve().parent / "data" / DESIGN_FILE


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else default_path()
    out.write_text(json.dumps(design_document(), separators=(",", ":")) + "\n", encoding="utf-8")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
