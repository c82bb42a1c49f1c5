"""The blind check of the identification (``twin ident benchmark``).

Stepped-sine recordings of the tower emulator's MuJoCo plant (it shares no code with the
twin) are written with the bearing's six parameters of eq. (5), c_alpha .. d_gamma,
drawn at random around Table 1 (``config/ident_benchmark.toml``), the sledge free on its
guide rollers and the sensors' noise and bias on; the sweep of one actuator is played
twice, at two amplitudes. The drawn parameters go to a file apart. The identification
then runs on the recordings alone, in worker processes that get nothing but the path
and start from Table 1, exactly as ``twin ident fit`` does; only after every fit is
written are the labels read back and scored: the relative error of every parameter, and
whether its 95 % interval holds the truth.
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from twin import params as params_mod
from twin.blas import limit_blas_threads
from twin.errors import InputError
from twin.ident.fit import C_KEY, D_KEY, PARAM_NAMES
from twin.params import config_dir
from twin.tomlconfig import read_toml

BENCHMARK_SCHEMA = "multi-twin.ident-benchmark.v1"


@dataclass
class Case:
    """One recording to make: its seed and the plant's bearing parameters."""

    name: str
    seed: int
    c_Nm_per_rad: list[float]
    d_Nms_per_rad: list[float]
    clock_drift_ppm: float = 0.0  # the sensor clock's rate error in this recording

    @property
    def truth(self) -> dict[str, float]:
        return dict(zip(PARAM_NAMES, self.c_Nm_per_rad + self.d_Nms_per_rad, strict=True))


def load_benchmark_config(path: str | Path | None = None) -> dict:
    """``config/ident_benchmark.toml``, its keys checked (errors name file and key)."""
    path = Path(path) if path else config_dir() / "ident_benchmark.toml"
    raw = read_toml(path)
    if raw.get("schema") != BENCHMARK_SCHEMA:
        raise InputError(f"{path}: key 'schema': expected {BENCHMARK_SCHEMA!r}")
    for key in ("seed", "rel_range", "clock_drift_ppm", "bounds", "sizes"):
        if key not in raw:
            raise InputError(f"{path}: missing key '{key}'")
    if not 0 < raw["rel_range"] < 1:
        raise InputError(f"{path}: key 'rel_range': must lie in (0, 1)")
    if not 0 <= raw["clock_drift_ppm"] < 1e4:
        raise InputError(f"{path}: key 'clock_drift_ppm': must lie in [0, 1e4)")
    for name, size in raw["sizes"].items():
        for key in ("cases", "scenario"):
            if key not in size:
                raise InputError(f"{path}: missing key 'sizes.{name}.{key}'")
        if not isinstance(size["cases"], int) or size["cases"] < 1:
            raise InputError(f"{path}: key 'sizes.{name}.cases': an integer >= 1")
    for key in ("c_rel", "d_rel", "coverage"):
        if key not in raw["bounds"]:
            raise InputError(f"{path}: missing key 'bounds.{key}'")
    return raw


def draw_cases(cfg: dict, size: str, seed: int | None = None) -> list[Case]:
    """The cases of one size: every parameter Table 1's times U(1 - r, 1 + r), the sensor
    clock's drift U(-x, x) ppm (x: ``clock_drift_ppm``; its own stream of draws)."""
    if size not in cfg["sizes"]:
        raise InputError(f"unknown benchmark size {size!r} (choose from "
                         f"{', '.join(cfg['sizes'])})")
    base = params_mod.load()
    c0, d0 = np.asarray(base[C_KEY], float), np.asarray(base[D_KEY], float)
    rng = np.random.default_rng(cfg["seed"] if seed is None else seed)
    clock_rng = np.random.default_rng([cfg["seed"] if seed is None else seed, 1])
    r, x = cfg["rel_range"], cfg["clock_drift_ppm"]
    cases = []
    for i in range(cfg["sizes"][size]["cases"]):
        factors = rng.uniform(1 - r, 1 + r, 6)
        cases.append(Case(f"case_{i:03d}", int(rng.integers(1, 2**31 - 1)),
                          (c0 * factors[:3]).tolist(), (d0 * factors[3:]).tolist(),
                          float(clock_rng.uniform(-x, x))))
    return cases


def recording_duration_s(scenario) -> float:
    """How long the scenario's excitation program plays, each block once (it would
    start over)."""
    exc = scenario["excitation"]
    blocks = max(len(exc["program"]), 1)
    return exc["start_s"] + blocks * len(exc["frequencies_hz"]) * exc["step_s"]


def _make(args) -> str:
    case_dict, scenario_name, path = args
    from twin.tower.offline import write_scenario_csv
    from twin.tower.scenario import load_scenario
    case = Case(**case_dict)
    scenario = load_scenario(scenario_name).with_effects({}, seed=case.seed)
    scenario.values["sensors"]["clock_drift_ppm"] = case.clock_drift_ppm
    plant = params_mod.load().replace(**{C_KEY: case.c_Nm_per_rad,
                                         D_KEY: case.d_Nms_per_rad})
    write_scenario_csv(scenario, recording_duration_s(scenario), path, params=plant)
    return path


def _identify(path: str) -> dict:
    """A worker's whole knowledge: the recording's path (and Table 1 to start from)."""
    from twin.ident.pipeline import identify_file
    t0 = time.perf_counter()
    result = identify_file(path)
    result["wall_s"] = time.perf_counter() - t0
    return result


def score(labels: dict[str, dict], results: dict[str, dict], bounds: dict) -> dict:
    """Errors and interval coverage of every case (see the module docstring)."""
    rows = []
    for name in sorted(labels):
        truth = Case(**labels[name]).truth
        res = results[name]
        row = {"case": name, "error": res.get("error"), "rel_error": {}, "covered": {},
               "wall_s": res.get("wall_s")}
        if res.get("error") is None:
            for p in PARAM_NAMES:
                lo, hi = res["ci95"][p]
                row["rel_error"][p] = res["params"][p] / truth[p] - 1.0
                row["covered"][p] = bool(lo <= truth[p] <= hi)
            row["chi2_per_dof"] = res["chi2_per_dof"]
            row["warnings"] = res["warnings"]
        c_err = [abs(row["rel_error"][p]) for p in PARAM_NAMES[:3] if p in row["rel_error"]]
        d_err = [abs(row["rel_error"][p]) for p in PARAM_NAMES[3:] if p in row["rel_error"]]
        row["ok"] = bool(res.get("error") is None and max(c_err) <= bounds["c_rel"]
                         and max(d_err) <= bounds["d_rel"])
        rows.append(row)
    fitted = [r for r in rows if r["error"] is None]
    covered = [v for r in fitted for v in r["covered"].values()]

    def worst(names):
        vals = [abs(r["rel_error"][p]) for r in fitted for p in names]
        return float(max(vals)) if vals else None

    coverage = float(np.mean(covered)) if covered else 0.0
    summary = {
        "cases": len(rows),
        "failed": sum(r["error"] is not None for r in rows),
        "within_bounds": sum(r["ok"] for r in rows),
        "c_rel_error_max": worst(PARAM_NAMES[:3]),
        "d_rel_error_max": worst(PARAM_NAMES[3:]),
        "c_rel_error_median": _median_abs(fitted, PARAM_NAMES[:3]),
        "d_rel_error_median": _median_abs(fitted, PARAM_NAMES[3:]),
        "ci95_coverage": coverage,
        "ci95_coverage_per_param": {p: float(np.mean([r["covered"][p] for r in fitted]))
                                    for p in PARAM_NAMES} if fitted else {},
        "cases_all_covered": sum(all(r["covered"].values()) for r in fitted),
        "bounds": bounds,
        "rows": rows,
    }
    summary["passed"] = bool(summary["within_bounds"] == len(rows)
                             and coverage >= bounds["coverage"])
    return summary


def _median_abs(rows, names) -> float | None:
    vals = [abs(r["rel_error"][p]) for r in rows for p in names]
    return float(np.median(vals)) if vals else None


def run_benchmark(size: str, out_dir: str | Path, jobs: int | None = None,
                  seed: int | None = None, config_path: str | Path | None = None,
                  log=print, reuse: bool = False) -> dict:
    """Generate, identify blind, then score (the module docstring). With ``reuse`` the
    recordings of an earlier run in ``out_dir`` are fitted again (the same blind way)
    instead of being made anew."""
    cfg = load_benchmark_config(config_path)
    scenario = cfg["sizes"][size]["scenario"]
    out = Path(out_dir)
    rec_dir, label_dir, fit_dir = out / "recordings", out / "labels", out / "fits"
    label_file = label_dir / "labels.json"
    jobs = jobs or min(cfg["sizes"][size]["cases"], os.cpu_count() or 1)
    t0 = time.perf_counter()
    if reuse:
        paths = sorted(str(p) for p in rec_dir.glob("*.csv"))
        if not label_file.exists() or not paths:
            raise InputError(f"{out}: no recordings and labels of an earlier run to reuse")
        fit_dir.mkdir(exist_ok=True)
        for old in fit_dir.glob("*.json"):
            old.unlink()
    else:
        cases = draw_cases(cfg, size, seed)
        for d in (rec_dir, label_dir, fit_dir):
            d.mkdir(parents=True, exist_ok=True)
        label_file.write_text(json.dumps({c.name: asdict(c) for c in cases}, indent=1))
        paths = [str(rec_dir / f"{c.name}.csv") for c in cases]
        with ProcessPoolExecutor(jobs, initializer=limit_blas_threads) as pool:
            jobs_args = [(asdict(c), scenario, p) for c, p in zip(cases, paths, strict=True)]
            for k, path in enumerate(pool.map(_make, jobs_args)):
                log(f"recording {k + 1} of {len(paths)}: {Path(path).name} "
                    f"({time.perf_counter() - t0:.0f} s)")
        del cases  # from here on nothing knows the labels until they are read back
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    with ProcessPoolExecutor(jobs, initializer=limit_blas_threads) as pool:
        for k, (path, result) in enumerate(zip(paths, pool.map(_identify, paths),
                                               strict=True)):
            (fit_dir / (Path(path).stem + ".json")).write_text(json.dumps(result))
            failed = f": {result['error']}" if result.get("error") else ""
            log(f"fit {k + 1} of {len(paths)}: {Path(path).stem} ({result['wall_s']:.1f} s)"
                f"{failed}")
    t_fit = time.perf_counter() - t0
    labels = json.loads(label_file.read_text())
    results = {p.stem: json.loads(p.read_text()) for p in fit_dir.glob("*.json")}
    summary = score(labels, results, cfg["bounds"])
    summary.update({"size": size, "jobs": jobs, "scenario": scenario,
                    "generate_s": t_gen, "identify_s": t_fit, "out": str(out)})
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
