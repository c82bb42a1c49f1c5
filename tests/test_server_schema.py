"""A schemathesis run over the server's own OpenAPI schema: generated requests (valid
and not) to every operation, with the token, must never get a server error (5xx), and
every answer must be what the schema says: a documented status, media type, headers and
body (errors as RFC 9457 problems), ``Allow`` on a 405 naming the path's methods, invalid
requests refused, the token required where the schema says so.

schemathesis's own command line drives it (its pytest plugin does not load under
pytest 9); its report and the failing cases are printed on failure."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from server_helpers import TOKEN, ServedTwin

pytestmark = pytest.mark.integration

SCHEMATHESIS = Path(sys.executable).with_name("schemathesis")

# every check of schemathesis but one, which cannot hold for this API:
# positive_data_acceptance wants every schema-valid request accepted, but the server
# refuses some for what no schema states: a file's content (an upload that is no
# recording), the data a car has buffered so far (comfort, gap), a name's suffix and
# characters of a stored file, f_hi_hz above f_lo_hz, at least one parameter to change.
EXCLUDED_CHECKS = "positive_data_acceptance"


def short_buffer_config(tmp_path) -> Path:
    """config/server.toml with a live buffer as long as the gap diagnosis's settle time
    (which it skips before it scores): a generated ``POST /api/gap`` of the live car is
    refused at once (no data left to score) rather than starting a diagnosis of a minute
    (test_server_gap runs those)."""
    from twin.gap.settings import load_settings
    from twin.params import config_dir
    settle_s = load_settings()["analysis"]["settle_s"]
    text = (config_dir() / "server.toml").read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("buffer_s ="))
    cfg = tmp_path / "server.toml"
    cfg.write_text(text.replace(line, f"buffer_s = {settle_s!r}"))
    return cfg


def test_the_server_answers_as_its_openapi_schema_says(tmp_path):
    with ServedTwin(tmp_path / "data", scenario="standstill", viser=False,
                    extra=("--max-upload-bytes", 200_000,
                           "--config", short_buffer_config(tmp_path))) as s:
        s.wait_for_car(samples=500)
        run = subprocess.run(
            [str(SCHEMATHESIS), "run", f"{s.url}/openapi.json", "--checks", "all",
             "--exclude-checks", EXCLUDED_CHECKS, "--header", f"Authorization: Bearer {TOKEN}",
             "--max-examples", "30", "--seed", "1", "--request-timeout", "60",
             "--phases", "examples,coverage,fuzzing", "--no-color"],
            capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL)
        server_log = s.proc.stderr
    report = run.stdout + run.stderr
    assert run.returncode == 0, f"{report}\n--- server ---\n{server_log[-5000:]}"
    cases = re.search(r"(\d+) generated, (\d+) passed", report)
    assert cases and int(cases.group(1)) >= 200 and cases.group(1) == cases.group(2), report
