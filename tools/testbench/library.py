"""The scenario library shipped with the package (``tools/testbench/scenarios``, package data).

The default set is ``scenarios/*.toml`` (what ``cdc-sil test`` runs without a PATH; it passes);
``scenarios/examples/`` holds scenarios kept out of it, such as the failing example that shows
what a failure looks like; ``scenarios/realtime/`` the realtime scenarios (the faults only a
realtime run can show: the axle frame that clocks a lockstep ECU dropped, the ECU's process
paused). They are kept out of the default set because their verdicts measure the host as
much as the ECU: on a shared machine whose timer loop misses 2 ms by 17-36 ms at p99, the
ECU's 20 ms receive deadline keeps firing and its failsafe may not end in time (a CI run of
the library saw the dropped-axle scenario stay in failsafe to its end at load ~3). Run them
on a quiet or dedicated host: ``cdc-sil test realtime/fault_drop_axle``. A library scenario is named by its path below ``scenarios`` without
``.toml`` (``class_c_50kmh``, ``examples/failing_comfort``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from plant.errors import ParameterError


def library_dir() -> Path:
    """The library's folder (package data of ``tools.testbench``)."""
    return Path(str(resources.files("tools.testbench").joinpath("scenarios")))


def default_set() -> list[Path]:
    return sorted(library_dir().glob("*.toml"))


def examples() -> list[Path]:
    return sorted((library_dir() / "examples").glob("*.toml"))


def realtime_set() -> list[Path]:
    """The realtime scenarios (not in the default set: see the module docstring)."""
    return sorted((library_dir() / "realtime").glob("*.toml"))


def library_name(path: Path) -> str:
    return path.relative_to(library_dir()).with_suffix("").as_posix()


def resolve_paths(paths) -> list[Path]:
    """Scenario files for ``cdc-sil test PATH...``: files, folders, library names; none = the default set."""
    from tools.testbench.spec import find_tests

    if not paths:
        return default_set()
    out: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.exists():
            out += find_tests([p])
            continue
        lib = library_dir() / f"{raw}.toml"
        if lib.is_file():
            out.append(lib)
            continue
        raise ParameterError(f"{raw}: no such file or folder, nor a library scenario (see cdc-sil test --list)")
    if not out:
        raise ParameterError(f"no scenario files in {', '.join(map(str, paths))}")
    return out


def library_listing() -> str:
    """``cdc-sil test --list``: each library scenario, its name and what it checks."""
    from tools.testbench.spec import load_test

    lines = [f"scenario library: {library_dir()}", "default set (cdc-sil test):"]
    for group, files in (("default", default_set()), ("realtime", realtime_set()), ("examples", examples())):
        if group == "realtime":
            lines.append("realtime (not in the default set: they measure the host too; run by name on a quiet host):")
        if group == "examples":
            lines.append("examples (not in the default set; run by name):")
        for f in files:
            spec = load_test(f)
            faults = ", ".join(sorted({x.kind for x in spec.faults})) or "none"
            lines.append(f"  {library_name(f):<32} {spec.name}  [faults: {faults}; "
                         f"{spec.scenario.duration_s:g} s {spec.scenario.mode}]")
    return "\n".join(lines)
