"""The integer kernel set and the pipeline are integers only: a source scan and the runtime state."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ecu.classifier.classifiers import RoadClassifierQ
from ecu.classifier.config import ClassifierConfig, kmh_to_raw
from ecu.classifier.synthetic import synthetic_run

ROOT = Path(__file__).resolve().parents[2]
#: Modules of the integer path: scanned for floats, true division and float math.
INTEGER_MODULES = tuple(f"ecu/classifier/{m}.py" for m in ("pipeline", "rules", "kernel", "kernels_q", "psd_q", "fit_q",
                                                            "gaps", "fused", "classifiers", "kernels_compiled",
                                                            "kernels_nb")) + ("ecu/fixed_point.py", "ecu/fixed_point_nb.py")
#: Calls that would bring floats into the integer path.
FLOAT_CALLS = {"float", "round", "log", "log2", "log10", "exp", "sqrt", "mean", "polyfit", "rfft", "fft",
               "float64", "float32", "divide", "true_divide", "linspace", "isfinite"}

CFG = ClassifierConfig()
GD_C = 256e-6


def _feed(clf, raw, speed_raw):
    return [o for x in raw if (o := clf.push_sample(int(x), speed_raw)) is not None]


def _float_uses(tree: ast.AST, where: str) -> list[str]:
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, (float, complex)):
            bad.append(f"{where}:{node.lineno}: float literal {node.value!r}")
        elif isinstance(node, (ast.BinOp, ast.AugAssign)) and isinstance(node.op, ast.Div):
            bad.append(f"{where}:{node.lineno}: true division")
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name in FLOAT_CALLS:
                bad.append(f"{where}:{node.lineno}: call {name}()")
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "math":
            bad.append(f"{where}:{node.lineno}: math.{node.attr}")
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            if any(m.split(".")[0] in {"math", "scipy", "statistics", "cmath"} for m in mods):
                bad.append(f"{where}:{node.lineno}: imports {mods}")
    return bad


def test_integer_path_source_has_no_floats() -> None:
    bad = []
    for rel in INTEGER_MODULES:
        src = (ROOT / rel).read_text(encoding="utf-8")
        tree = ast.parse(src)
        # docstrings are text, not code
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef)) and node.body and \
                    isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant):
                node.body = node.body[1:]
        bad += _float_uses(tree, rel)
    assert not bad, "float arithmetic in the integer path:\n" + "\n".join(bad)


def test_the_scan_catches_floats() -> None:
    tree = ast.parse("a = 1.5\nb = x / y\nc = math.sqrt(2)\nd = np.log10(x)\nimport math\n")
    hits = _float_uses(tree, "t")
    kinds = {h.split(": ", 1)[1].split(" ")[0] for h in hits}
    assert len(hits) == 6 and kinds >= {"float", "true", "math.sqrt", "call", "imports"}


def _walk_state(obj, path, seen, bad):
    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, (bool, int, str, type(None))):
        return
    if isinstance(obj, float):
        bad.append(path)
    elif isinstance(obj, np.ndarray):
        if not np.issubdtype(obj.dtype, np.integer):
            bad.append(f"{path} dtype {obj.dtype}")
    elif isinstance(obj, np.integer):
        return
    elif isinstance(obj, (list, tuple)) or type(obj).__name__ == "deque":
        for i, v in enumerate(obj):
            _walk_state(v, f"{path}[{i}]", seen, bad)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _walk_state(v, f"{path}[{k!r}]", seen, bad)
    elif hasattr(obj, "__slots__"):
        for s in obj.__slots__:
            _walk_state(getattr(obj, s, None), f"{path}.{s}", seen, bad)


@pytest.mark.parametrize("kernels", ["pure", "compiled"])
def test_integer_classifier_state_is_integer_at_runtime(synth_tables, kernels: str) -> None:
    if kernels == "compiled":
        pytest.importorskip("numba")
    c = RoadClassifierQ(CFG, synth_tables, kernels)
    raw, _q = synthetic_run(GD_C, 50 / 3.6, 30, seed=10)
    outs = _feed(c, raw, kmh_to_raw(50))
    assert outs[-1].valid
    bad: list[str] = []
    skip = {"config", "kernels", "_rom", "_bands", "_fft"}  # configuration, ROM tables (ints), CMSIS handle
    state = {**vars(c), **{f"kernels.{k}": v for k, v in vars(c.kernels).items()}}
    assert "kernels._ring" in state and "_ring_speed" in state and "hold" in state
    for name, value in state.items():
        if name.split(".")[-1] not in skip:
            _walk_state(value, name, set(), bad)
    for name in ("fir_q15", "hann_q15", "bias_q16", "psd_const_q16", "log2_rate_over_n_q16"):
        _walk_state(getattr(c.kernels._rom, name), f"rom.{name}", set(), bad)
    for o in outs:
        for f in dataclasses.fields(o):
            v = getattr(o, f.name)
            if not isinstance(v, (int, bool)):
                bad.append(f"output.{f.name} = {v!r}")
    assert not bad, "non-integer state: " + ", ".join(bad[:10])
