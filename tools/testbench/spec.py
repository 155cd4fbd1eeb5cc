"""A test scenario file: the plant's scenario plus ``[expect]``, ``[[expect.signal]]``, ``[[fault]]``.

The plant's loader stays in its layer and knows nothing of tests: :func:`load_test` splits the
parsed TOML into the test keys (:data:`TEST_KEYS`, parsed here and in
:mod:`tools.testbench.expectations` and :mod:`tools.testbench.faults`) and the rest, which
goes to :func:`plant.scenario.loader.scenario_from_mapping` unchanged (so its unknown keys are
refused there, with their names, as for ``cdc-sil run``). :meth:`TestSpec.write_plant_scenario`
writes that rest as the run's own scenario file, which is what the plant process reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from plant.errors import ParameterError
from tools.testbench.expectations import Expectations, parse_expectations
from tools.testbench.faults import FaultSpec, parse_faults

#: the keys of a test scenario that are not the plant's
TEST_KEYS = ("expect", "fault", "expect_fail")
#: the run's copy of the plant's part
PLANT_SCENARIO_FILE = "scenario.toml"


@dataclass(frozen=True)
class TestSpec:
    """One test scenario.

    Attributes
    ----------
    path : str
        The file it came from (or ``"<dict>"``).
    plant_doc : dict
        The plant's part of the document (``vehicle_params`` made absolute).
    scenario : plant.scenario.Scenario
    expect : Expectations
    faults : tuple of FaultSpec
    expect_fail : bool
        The scenario is an example of a failure: its checks are expected to fail.
    """

    __test__ = False  # not a pytest test class

    path: str
    plant_doc: Mapping[str, Any]
    scenario: Any
    expect: Expectations
    faults: tuple[FaultSpec, ...]
    expect_fail: bool = False

    @property
    def name(self) -> str:
        return self.scenario.name

    def write_plant_scenario(self, folder: str | Path) -> Path:
        """The plant's part as ``FOLDER/scenario.toml`` (what the plant process is given)."""
        import tomli_w

        from dbc.link.outfile import write_output_text

        path = Path(folder) / PLANT_SCENARIO_FILE
        write_output_text(path, tomli_w.dumps(dict(self.plant_doc)))
        return path


def spec_from_mapping(data: Mapping[str, Any], *, base_dir: str | Path | None = None,
                      source: str = "<dict>") -> TestSpec:
    """A :class:`TestSpec` from a mapping shaped like the TOML file; errors name ``source``."""
    from plant.scenario.loader import scenario_from_mapping

    if not isinstance(data, Mapping):
        raise ParameterError(f"{source}: a test scenario must be a table, got {type(data).__name__}")
    plant_doc = {k: v for k, v in data.items() if k not in TEST_KEYS}
    if isinstance(plant_doc.get("vehicle_params"), str) and base_dir is not None:
        p = Path(plant_doc["vehicle_params"])
        plant_doc["vehicle_params"] = str(p if p.is_absolute() else (Path(base_dir) / p).resolve())
    scenario = scenario_from_mapping(plant_doc, base_dir=base_dir, source=source)
    try:
        faults = parse_faults(data["fault"], scenario) if "fault" in data else ()
        expect = parse_expectations(data.get("expect", {}), n_faults=len(faults))
        if expect.confirmed_dtcs and scenario.duration_s < 2.0:
            raise ParameterError("expect.confirmed_dtcs: the tester reads 1 s before the end, so duration_s "
                                 f"must be at least 2 s, got {scenario.duration_s:g}")
        expect_fail = data.get("expect_fail", False)
        if not isinstance(expect_fail, bool):
            raise ParameterError(f"expect_fail must be true or false, got {expect_fail!r}")
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None
    return TestSpec(path=source, plant_doc=plant_doc, scenario=scenario, expect=expect, faults=faults,
                    expect_fail=expect_fail)


def load_test(path: str | Path) -> TestSpec:
    """Read and check a test scenario file (ParameterError names the file and the key)."""
    from plant.params import read_toml

    p = Path(path)
    return spec_from_mapping(read_toml(p), base_dir=p.parent, source=str(p))


def find_tests(paths) -> list[Path]:
    """The scenario files of ``paths``: files as given, folders searched for ``*.toml`` (sorted)."""
    out: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            out += sorted(q for q in p.rglob("*.toml") if q.is_file())
        elif p.is_file():
            out.append(p)
        else:
            raise ParameterError(f"{p}: no such file or folder")
    return out
