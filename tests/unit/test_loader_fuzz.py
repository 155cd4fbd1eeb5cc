"""Property-based fuzzing of the input-file loaders: a bad file gets one typed, one-line error.

Loaders under test: the scenario (``plant.scenario.load_scenario``), the vehicle parameters
(``plant.params.load_vehicle_params``), the ECU configuration (``ecu.config.load_ecu_config``)
and the transfer-function tables (``ecu.classifier.tables.load_transfer_tables``). Inputs are
valid shipped files mutated by hypothesis: a value at a random path replaced by a value of
another type or out of range, a key deleted, an unknown key added, the text cut short, bytes
inserted or the file replaced by noise. Each load must either succeed (the mutation was
harmless) or raise the package's typed error with a one-line message that names the file or
the offending key; any other exception is a failure. From the command line the same files
give a one-line ``cdc-sil CMD: error: ...`` and exit code 2, never a traceback.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from importlib import resources
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ecu.config import EcuConfig, load_ecu_config
from ecu.errors import CalibrationError, ConfigError
from ecu.classifier.tables import checksum_of, load_transfer_tables
from plant.errors import ParameterError
from plant.params import load_vehicle_params
from plant.scenario import load_scenario

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


# ------------------------------------------------------------------ a small TOML writer
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict) -> str:
    """TOML text of a document of scalars, lists, tables and arrays of tables."""
    lines, tables = [], []
    for k, v in doc.items():
        if isinstance(v, dict):
            tables.append((k, v, False))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v, True))
        else:
            lines.append(f"{json.dumps(k)} = {_toml_value(v)}")
    for k, v, is_array in tables:
        for tab in (v if is_array else [v]):
            lines.append(f"[[{json.dumps(k)}]]" if is_array else f"[{json.dumps(k)}]")
            lines += [f"{json.dumps(kk)} = {_toml_value(vv)}" for kk, vv in tab.items()]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ mutations
WEIRD = st.one_of(
    st.integers(min_value=-2**70, max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 0.0, -0.0, 1e308, -1e308, 5e-324, "", "Z", "nan", True, False]),
    st.text(max_size=12),
    st.lists(st.integers(-5, 5), max_size=4),
    st.dictionaries(st.sampled_from(["x", "level", "length_m"]), st.integers(-3, 3), max_size=2),
)


def _paths(doc, prefix=()):
    """Every (path, value) of a nested document (dict keys and list indices)."""
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        yield prefix + (k,), v
        yield from _paths(v, prefix + (k,))


def _parent(doc, path):
    for k in path[:-1]:
        doc = doc[k]
    return doc


@st.composite
def mutated(draw, base: dict, max_list: int = 50):
    """A deep copy of ``base`` with one to three mutations; returns (doc, touched key names)."""
    doc = copy.deepcopy(base)
    touched: set[str] = set()
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p, v in _paths(doc) if not (isinstance(p[-1], int) and p[-1] >= max_list)]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = _parent(doc, path)
        op = draw(st.sampled_from(["replace", "delete", "add"]))
        touched.update(str(k) for k in path if isinstance(k, str))
        if op == "replace":
            parent[path[-1]] = draw(WEIRD)
        elif op == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            key = draw(st.sampled_from(["bogus_key", "m3_kgs", "levels", "speed_kmh"]))
            touched.add(key)
            parent[key] = draw(WEIRD)
        else:
            parent.append(draw(WEIRD))
    return doc, touched


TEXT_DAMAGE = st.one_of(
    st.tuples(st.just("cut"), st.floats(0.0, 1.0)),
    st.tuples(st.just("insert"), st.floats(0.0, 1.0), st.binary(min_size=1, max_size=8)),
    st.tuples(st.just("noise"), st.binary(max_size=64)),
)


def damage(raw: bytes, how) -> bytes:
    if how[0] == "cut":
        return raw[: int(len(raw) * how[1])]
    if how[0] == "insert":
        i = int(len(raw) * how[1])
        return raw[:i] + how[2] + raw[i:]
    return how[1]


def assert_one_line(exc: BaseException, path: Path, touched: set[str] | None = None) -> None:
    msg = str(exc)
    assert msg.strip(), f"empty message from {type(exc).__name__}"
    assert "\n" not in msg.strip(), f"multi-line message: {msg!r}"
    assert "Traceback" not in msg
    if touched is not None:
        named = str(path) in msg or path.name in msg or any(k in msg for k in touched)
        assert named, f"message names neither the file nor a touched key {sorted(touched)}: {msg!r}"


def _load_expect(loader, path: Path, errors, touched=None):
    try:
        return loader(path)
    except errors as exc:
        assert_one_line(exc, path, touched)
        return None


# ------------------------------------------------------------------ base documents
def _data(pkg: str, name: str) -> bytes:
    return resources.files(pkg).joinpath("data", name).read_bytes()


SCENARIO_RAW = _data("plant", "default_scenario.toml")
SCENARIO = tomllib.loads(SCENARIO_RAW.decode())
VEHICLE_RAW = _data("plant", "nominal.toml")
VEHICLE = tomllib.loads(VEHICLE_RAW.decode())
ECU_DOC = {"failsafe_current_ma": 800, "failsafe_hold_ns": 20_000_000, "recover_cycles": 50,
           "beta_by_level": [1.0, 1.0, 1.0, 0.6, 0.6, 0.3, 0.3, 0.3], "classifier_sensor": "axle",
           "current_min_ma": 300, "current_max_ma": 1600}
ECU_RAW = to_toml(ECU_DOC).encode()
TABLES_RAW = _data("ecu", "transfer_tables_v1.json")
TABLES = json.loads(TABLES_RAW)


def test_base_files_load(tmp_path: Path) -> None:
    """The unmutated documents are valid (else every property below would be vacuous)."""
    for name, raw, loader in (("s.toml", to_toml(SCENARIO).encode(), load_scenario),
                              ("v.toml", to_toml(VEHICLE).encode(), load_vehicle_params),
                              ("e.toml", ECU_RAW, load_ecu_config)):
        p = tmp_path / name
        p.write_bytes(raw)
        loader(p)
    p = tmp_path / "t.json"
    p.write_bytes(TABLES_RAW)
    load_transfer_tables(p)


# ------------------------------------------------------------------ TOML loaders
TOML_LOADERS = {
    "scenario": (SCENARIO, SCENARIO_RAW, load_scenario, ParameterError),
    "vehicle": (VEHICLE, VEHICLE_RAW, load_vehicle_params, ParameterError),
    "ecu_config": (ECU_DOC, ECU_RAW, load_ecu_config, ConfigError),
}


@pytest.mark.parametrize("which", sorted(TOML_LOADERS))
@SETTINGS
@given(data=st.data())
def test_toml_loader_mutated_document(which: str, data, tmp_path: Path) -> None:
    base, _raw, loader, err = TOML_LOADERS[which]
    doc, touched = data.draw(mutated(base))
    p = tmp_path / f"{which}.toml"
    try:
        text = to_toml(doc)
    except TypeError:  # a shape TOML cannot hold (e.g. a list mixing tables and values)
        return
    p.write_text(text, encoding="utf-8")
    _load_expect(loader, p, err, touched)


@pytest.mark.parametrize("which", sorted(TOML_LOADERS))
@SETTINGS
@given(how=TEXT_DAMAGE)
def test_toml_loader_damaged_text(which: str, how, tmp_path: Path) -> None:
    _base, raw, loader, err = TOML_LOADERS[which]
    p = tmp_path / f"{which}.toml"
    p.write_bytes(damage(raw, how))
    # damaged text: the message must at least name the file (the key may be gone)
    _load_expect(loader, p, err, set())


# ------------------------------------------------------------------ transfer tables
def _table_paths(doc):
    """Mutation sites of the table file: everything except the bulk of the H arrays."""
    return {k: v for k, v in doc.items()}


@SETTINGS
@given(data=st.data(), reseal=st.booleans())
def test_transfer_tables_mutated_document(data, reseal: bool, tmp_path: Path) -> None:
    """Mutated table files; ``reseal`` recomputes the checksum so the deeper checks run too."""
    doc, touched = data.draw(mutated(TABLES, max_list=3))
    if reseal and isinstance(doc, dict):
        try:
            doc["checksum"] = checksum_of(doc)
        except (ValueError, TypeError):  # NaN cannot be canonical JSON: leave the old checksum
            pass
    p = tmp_path / "tables.json"
    p.write_text(json.dumps(doc), encoding="utf-8")
    tables = _load_expect(load_transfer_tables, p, CalibrationError, None)
    if tables is not None:
        # a file that loads must also build the ECU's classifier or be refused with a typed error
        from ecu.app import build_classifier

        try:
            build_classifier(EcuConfig(), tables)
        except (CalibrationError, ConfigError) as exc:
            assert_one_line(exc, p)


@SETTINGS
@given(how=TEXT_DAMAGE)
def test_transfer_tables_damaged_text(how, tmp_path: Path) -> None:
    p = tmp_path / "tables.json"
    p.write_bytes(damage(TABLES_RAW, how))
    _load_expect(load_transfer_tables, p, CalibrationError, None)


def test_missing_files_are_typed_or_oserror(tmp_path: Path) -> None:
    """A file that does not exist: OSError (the CLI turns it into one line) or the typed error."""
    missing = tmp_path / "nope.toml"
    for loader in (load_scenario, load_vehicle_params, load_ecu_config):
        with pytest.raises(OSError):
            loader(missing)
    with pytest.raises(CalibrationError, match="cannot read"):
        load_transfer_tables(tmp_path / "nope.json")


# ------------------------------------------------------------------ command line
BAD_SCENARIOS = {
    "unknown_key": 'name = "x"\nbogus = 1\n[[road]]\nlevel = "C"\nlength_m = 100.0\nv_kmh = 50.0\n',
    "bad_level": '[[road]]\nlevel = "Q"\nlength_m = 100.0\nv_kmh = 50.0\n',
    "not_toml": "[[road]\nlevel = ",
    "binary": b"\xff\xfe\x00garbage",
    "negative_length": '[[road]]\nlevel = "C"\nlength_m = -5.0\nv_kmh = 50.0\n',
}


def _cli(argv, capsys) -> tuple[int, str]:
    from tools.cli import main

    rc = main(argv)
    err = capsys.readouterr().err
    return rc, err


def _write(p: Path, content) -> Path:
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content, encoding="utf-8")
    return p


@pytest.mark.parametrize("case", sorted(BAD_SCENARIOS))
@pytest.mark.parametrize("command", ["run", "plant"])
def test_cli_bad_scenario_one_line(command: str, case: str, tmp_path: Path, capsys) -> None:
    """Refused before any process or bus is opened: one line on stderr, exit code 2."""
    p = _write(tmp_path / f"{case}.toml", BAD_SCENARIOS[case])
    extra = ["--out", str(tmp_path / "out")] if command == "run" else []
    rc, err = _cli([command, "--scenario", str(p), *extra], capsys)
    assert rc == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"cdc-sil {command}: error: "), err
    assert "Traceback" not in err


def test_cli_bad_vehicle_params_one_line(tmp_path: Path, capsys) -> None:
    veh = _write(tmp_path / "veh.toml", VEHICLE_RAW.decode().replace("m3_kg = 650.0", "m3_kg = -650.0"))
    sc = _write(tmp_path / "sc.toml", f'vehicle_params = {json.dumps(str(veh))}\n'
                '[[road]]\nlevel = "C"\nlength_m = 100.0\nv_kmh = 50.0\n')
    rc, err = _cli(["plant", "--scenario", str(sc)], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "m3_kg" in err, err


@pytest.mark.parametrize("what,content,needle", [
    ("config", "failsafe_current_ma = 99999\n", "failsafe_current_ma"),
    ("config", "no_such_key = 1\n", "no_such_key"),
    ("config", b"\xff\xfe", "ecu.bad"),
    ("tables", '{"format": "cdc-sil-transfer-tables"', "JSON"),
    ("tables", json.dumps({**TABLES, "format_version": 99}), "format_version"),
    ("tables", TABLES_RAW.decode().replace('"bin_lo"', '"bin_lx"', 1), "checksum"),
])
def test_cli_bad_ecu_files_one_line(what: str, content, needle: str, tmp_path: Path, capsys) -> None:
    p = _write(tmp_path / ("ecu.bad" if what == "config" else "tables.json"), content)
    rc, err = _cli(["budget", f"--{what}", str(p)], capsys)
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("cdc-sil budget: error: ") and needle in lines[0], err
