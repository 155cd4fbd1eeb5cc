"""The JUnit XML report of a suite, in the shape GitLab, Jenkins and GitHub read.

One ``<testsuite>`` per scenario, one ``<testcase>`` per check (``classname`` =
``cdc-sil.SCENARIO``, ``name`` = the check); a failed check has a ``<failure>`` with the
verdict's message, a scenario that could not run one ``run`` testcase with an ``<error>``.
Every testcase's ``<system-out>`` carries the run folder as ``[[ATTACHMENT|/abs/path]]``,
the attachment convention of Jenkins' JUnit attachments plugin and GitLab's test reports.
An ``expect_fail`` scenario's failed checks are reported as passing, their message in
``<system-out>``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path


def _case(suite: ET.Element, classname: str, name: str, wall_s: float) -> ET.Element:
    return ET.SubElement(suite, "testcase", classname=classname, name=name, time=f"{wall_s:.3f}")


def junit_tree(results) -> ET.ElementTree:
    """The report of ``results`` (:class:`tools.testbench.runner.TestResult`, in suite order)."""
    root = ET.Element("testsuites", name="cdc-sil test")
    totals = {"tests": 0, "failures": 0, "errors": 0}
    wall = 0.0
    for r in results:
        classname = f"cdc-sil.{Path(r.path).stem if r.path != '<dict>' else r.name}"
        attachment = f"[[ATTACHMENT|{Path(r.out).resolve()}]]"
        suite = ET.SubElement(root, "testsuite", name=r.name, file=r.path, time=f"{r.wall_s:.3f}")
        n = {"tests": 0, "failures": 0, "errors": 0}
        if r.error is not None and not r.verdicts:
            tc = _case(suite, classname, "run", r.wall_s)
            ET.SubElement(tc, "error", message=r.error, type="run").text = r.error
            ET.SubElement(tc, "system-out").text = attachment
            n["tests"] += 1
            n["errors"] += 1
        for v in r.verdicts:
            tc = _case(suite, classname, v["check"], 0.0)
            n["tests"] += 1
            out = [attachment]
            if not v["passed"] and not r.expect_fail:
                ET.SubElement(tc, "failure", message=v["message"], type="verdict").text = (
                    f"measured {v['measured']}, limit {v['limit']}, at t={v['t_s']} s, x={v['x_m']} m")
                n["failures"] += 1
            elif not v["passed"]:
                out.append(f"expected failure: {v['message']}")
            ET.SubElement(tc, "system-out").text = "\n".join(out)
        if r.expect_fail and r.verdicts and not r.passed:  # an example that was to fail and did not
            tc = _case(suite, classname, "expect_fail", 0.0)
            ET.SubElement(tc, "failure", message="every check passed, but the scenario is marked expect_fail",
                          type="verdict")
            ET.SubElement(tc, "system-out").text = attachment
            n["tests"] += 1
            n["failures"] += 1
        for k, v in n.items():
            suite.set(k, str(v))
            totals[k] += v
        wall += r.wall_s
    for k, v in totals.items():
        root.set(k, str(v))
    root.set("time", f"{wall:.3f}")
    ET.indent(root)
    return ET.ElementTree(root)


def write_junit(path: str | Path, results) -> Path:
    """Write the report to ``path`` (UTF-8, with an XML declaration)."""
    import io

    from dbc.link.outfile import write_output_text

    buf = io.BytesIO()
    junit_tree(results).write(buf, encoding="utf-8", xml_declaration=True)
    write_output_text(Path(path), buf.getvalue().decode("utf-8") + "\n")
    return Path(path)
