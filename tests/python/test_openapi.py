"""The OpenAPI document is exact: Schemathesis (pinned) generates requests from it, valid and
invalid, and checks every answer against it (`--checks all`: status codes, content types, response
and SSE-event schemas, that valid data is accepted and invalid data refused, no server errors),
against the real binary. Seeded and bounded in examples, so it runs in about a minute."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from conftest import ROOT

SCHEMATHESIS = Path(sys.executable).parent / "schemathesis"


def test_schemathesis_finds_nothing_against_the_document(serve):
    srv = serve()
    out = subprocess.run(
        [str(SCHEMATHESIS), "--config-file", str(ROOT / "tests" / "schemathesis.toml"), "--no-color", "run",
         f"{srv.url}/api/v1/openapi.json", "--checks", "all", "--max-examples", "25", "--seed", "7",
         "--request-timeout", "5"],
        capture_output=True, text=True, timeout=600)
    report = out.stdout[-6000:]
    assert out.returncode == 0, report
    assert "No issues found" in report or " passed" in report, report
    assert "failures" not in report.lower().split("summary")[-1], report
