"""The JUnit XML shape GitLab, Jenkins and GitHub read, checked element by element (the bench's tests)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

#: the JUnit XML shape GitLab, Jenkins and GitHub read: element -> required attributes, children
JUNIT_SHAPE = {
    "testsuites": ({"name", "tests", "failures", "errors", "time"}, {"testsuite"}),
    "testsuite": ({"name", "tests", "failures", "errors", "time"}, {"testcase"}),
    "testcase": ({"classname", "name", "time"}, {"failure", "error", "skipped", "system-out"}),
    "failure": ({"message", "type"}, set()),
    "error": ({"message", "type"}, set()),
    "system-out": (set(), set()),
}


def check_shape(el: ET.Element) -> None:
    attrs, children = JUNIT_SHAPE[el.tag]
    assert attrs <= set(el.attrib), (el.tag, el.attrib)
    for child in el:
        assert child.tag in children, (el.tag, child.tag)
        check_shape(child)
    if el.tag in ("testsuites", "testsuite"):
        inner = list(el.iter("testcase"))
        assert int(el.get("tests")) == len(inner)
        assert int(el.get("failures")) == sum(1 for tc in inner if tc.find("failure") is not None)
