"""The scenario library shipped with the package (``tools/testbench/scenarios``, package data).

The default set is ``scenarios/*.toml`` (what ``cdc-sil test`` runs without a PATH; it passes);
``scenarios/examples/`` holds scenarios kept out of it, such as the failing example that shows
what a failure looks like. A library scenario is named by its path below ``scenarios`` without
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
    for group, files in (("default", default_set()), ("examples", examples())):
        if group == "examples":
            lines.append("examples (not in the default set; run by name):")
        for f in files:
            spec = load_test(f)
            faults = ", ".join(sorted({x.kind for x in spec.faults})) or "none"
            lines.append(f"  {library_name(f):<32} {spec.name}  [faults: {faults}; "
                         f"{spec.scenario.duration_s:g} s {spec.scenario.mode}]")
    return "\n".join(lines)
