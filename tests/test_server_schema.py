"""A schemathesis run over the server's own OpenAPI schema: generated requests (valid
and not) to every operation, with the token, must never get a server error (5xx).

schemathesis's own command line drives it (its pytest plugin does not load under
pytest 9); its report and the failing cases are printed on failure."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from server_helpers import TOKEN, ServedTwin

SCHEMATHESIS = Path(sys.executable).with_name("schemathesis")


def test_no_server_errors_over_the_openapi_schema(tmp_path):
    with ServedTwin(tmp_path / "data", scenario="standstill", viser=False,
                    extra=("--max-upload-bytes", 200_000)) as s:
        s.wait_for_car(samples=500)
        run = subprocess.run(
            [str(SCHEMATHESIS), "run", f"{s.url}/openapi.json", "--checks",
             "not_a_server_error", "--header", f"Authorization: Bearer {TOKEN}",
             "--max-examples", "30", "--seed", "1", "--request-timeout", "60",
             "--phases", "examples,coverage,fuzzing", "--no-color"],
            capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL)
        server_log = s.proc.stderr
    report = run.stdout + run.stderr
    assert run.returncode == 0, f"{report}\n--- server ---\n{server_log[-5000:]}"
    cases = re.search(r"(\d+) generated, (\d+) passed", report)
    assert cases and int(cases.group(1)) >= 200 and cases.group(1) == cases.group(2), report
