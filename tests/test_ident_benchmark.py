"""The blind check of the identification (twin ident benchmark) at CI size: recordings of
the MuJoCo plant (free sledge, sensor noise and bias, two amplitudes on actuator 1) with
the bearing's six parameters drawn within +-40 % of Table 1, fitted from their paths
alone. Every case must be within the issue's bounds (c 2 %, d 5 %); the interval
coverage of four cases is printed (``pytest -s``), the full size's 20 cases judge it.
The scoring itself is checked on made-up fits."""

import json

import numpy as np
import pytest

from twin.ident.accuracy import Case, draw_cases, load_benchmark_config, score
from twin.ident.fit import PARAM_NAMES

pytest.importorskip("mujoco")
pytestmark = pytest.mark.slow


def _label(c, d):
    return {"name": "x", "seed": 1, "c_Nm_per_rad": c, "d_Nms_per_rad": d}


def _fit(values, half_rel=0.01, error=None):
    if error:
        return {"error": error}
    return {"params": dict(zip(PARAM_NAMES, values, strict=True)),
            "ci95": {p: [v * (1 - half_rel), v * (1 + half_rel)]
                     for p, v in zip(PARAM_NAMES, values, strict=True)},
            "chi2_per_dof": 1.0, "warnings": []}


def test_score_counts_errors_coverage_and_failures():
    bounds = {"c_rel": 0.02, "d_rel": 0.05, "coverage": 0.9}
    truth = [1.0, 2.0, 3.0, 10.0, 20.0, 30.0]
    labels = {"a": _label(truth[:3], truth[3:]), "b": _label(truth[:3], truth[3:]),
              "c": _label(truth[:3], truth[3:])}
    results = {"a": _fit(truth),                                   # exact, covered
               "b": _fit([1.03, 2.0, 3.0, 10.0, 20.0, 30.0]),      # c 3 % off, not covered
               "c": _fit(None, error="no steps")}
    s = score(labels, results, bounds)
    assert s["cases"] == 3 and s["failed"] == 1 and s["within_bounds"] == 1
    assert s["c_rel_error_max"] == pytest.approx(0.03)
    assert s["ci95_coverage"] == pytest.approx(11 / 12)
    assert not s["passed"]
    s = score({"a": labels["a"]}, {"a": results["a"]}, bounds)
    assert s["passed"] and s["ci95_coverage"] == 1.0


def test_cases_are_drawn_within_the_range():
    cfg = load_benchmark_config()
    cases = draw_cases(cfg, "full")
    assert len(cases) == cfg["sizes"]["full"]["cases"] == 20
    ref = Case(**{**json.loads(json.dumps(cases[0].__dict__))})
    assert ref.truth == cases[0].truth
    from twin import params as params_mod
    base = params_mod.load()
    table1 = list(base["bearing.c_Nm_per_rad"]) + list(base["bearing.d_Nms_per_rad"])
    factors = [v / t for c in cases for v, t in zip(c.truth.values(), table1, strict=True)]
    r = cfg["rel_range"]
    assert min(factors) >= 1 - r and max(factors) <= 1 + r
    assert max(factors) - min(factors) > r  # drawn, not all alike
    drift = np.array([c.clock_drift_ppm for c in cases])
    x = cfg["clock_drift_ppm"]
    assert np.all(np.abs(drift) <= x) and drift.min() < -x / 2 and drift.max() > x / 2


def test_benchmark_ci_size(tmp_path):
    from twin.ident.accuracy import run_benchmark
    summary = run_benchmark("ci", tmp_path, jobs=2, log=print)
    labels_mtime = (tmp_path / "labels" / "labels.json").stat().st_mtime
    fits = list((tmp_path / "fits").glob("*.json"))
    assert len(fits) == summary["cases"]
    # the labels were on disk before any fit was: written apart, read back only at the end
    assert all(f.stat().st_mtime >= labels_mtime for f in fits)
    print(f"\nident benchmark (ci): {summary['within_bounds']} of {summary['cases']} within "
          f"bounds, c max {summary['c_rel_error_max']:.2e}, d max "
          f"{summary['d_rel_error_max']:.2e}, coverage {summary['ci95_coverage']:.2f}")
    assert summary["failed"] == 0, [r["error"] for r in summary["rows"] if r["error"]]
    bad = [(r["case"], r["rel_error"]) for r in summary["rows"] if not r["ok"]]
    assert not bad, f"cases outside c 2 % / d 5 %: {bad}"
