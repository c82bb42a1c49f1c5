"""The blind check of the gap diagnosis (``twin gap benchmark``).

Emulator recordings of one scenario, each with a hidden effect (or none, or two) at a
random strength and seed (``config/gap_benchmark.toml``), are written as MCAP files;
their labels go to a file apart. The diagnosis then runs on the recordings alone, in
worker processes that get nothing but the path; only after every diagnosis is written
are the labels read and compared: confusion matrix, top-1 accuracy, ``none`` claimed
where an effect is present, the error of the fitted effect parameters, and the median
held-out shrink of the gap.
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from twin import params as params_mod
from twin.errors import InputError
from twin.gap.effects import EFFECT_NAMES
from twin.params import config_dir
from twin.tomlconfig import read_toml

BENCHMARK_SCHEMA = "multi-twin.gap-benchmark.v1"
PARAMETER_KEYS = ("bearing.c_Nm_per_rad", "bearing.d_Nms_per_rad")
PARAM_TOLERANCE = 0.10  # the bound on the fitted effect parameters


@dataclass
class Case:
    """One recording to make: the hidden effects (emulator scenario form), a change of
    the plant's parameters (parameter_error), and what the diagnosis should find."""

    name: str
    seed: int
    effects: dict = field(default_factory=dict)
    param_change: dict | None = None  # {"key", "axis", "rel"}
    label: list[str] = field(default_factory=list)
    truth: dict = field(default_factory=dict)


def load_benchmark_config(path: str | Path | None = None) -> dict:
    path = Path(path) if path else config_dir() / "gap_benchmark.toml"
    raw = read_toml(path)
    if raw.get("schema") != BENCHMARK_SCHEMA:
        raise InputError(f"{path}: key 'schema': expected {BENCHMARK_SCHEMA!r}")
    for key in ("scenario", "duration_s", "seed", "sizes", "pairs", "strength"):
        if key not in raw:
            raise InputError(f"{path}: missing key '{key}'")
    missing = [e for e in EFFECT_NAMES if e not in raw["strength"]]
    if missing:
        raise InputError(f"{path}: no [strength.{missing[0]}] section")
    return raw


# ---- drawing the cases ---------------------------------------------------------------
def _uniform(rng, lo_hi):
    return float(rng.uniform(*lo_hi))


def _log_uniform(rng, lo_hi):
    return float(np.exp(rng.uniform(*np.log(lo_hi))))


def _draw(effect: str, s: dict, rng, fs_hz: float) -> tuple[dict, dict, dict | None]:
    """(emulator effects, truth in the diagnosis's terms, parameter change)."""
    sign = 1.0 if rng.random() < 0.5 else -1.0
    if effect == "parameter_error":
        key = PARAMETER_KEYS[int(rng.integers(2))]
        axis = int(rng.integers(3))
        rel = sign * _uniform(rng, s["rel_change"])
        change = np.zeros(6)
        change[3 * PARAMETER_KEYS.index(key) + axis] = rel
        return {}, {"c_rel_change": change[:3].tolist(), "d_rel_change": change[3:].tolist()}, \
            {"key": key, "axis": axis, "rel": rel}
    if effect == "structural_mode":
        d = np.zeros(3)
        d[int(rng.integers(3))] = 1.0
        tilt = rng.normal(size=3)
        tilt -= (tilt @ d) * d
        d = d + np.tan(_uniform(rng, s["tilt_rad"])) * tilt / np.linalg.norm(tilt)
        p = {"f_hz": _log_uniform(rng, s["f_hz_log"]), "zeta": _uniform(rng, s["zeta"]),
             "gain": _uniform(rng, s["gain"]), "direction": (d / np.linalg.norm(d)).tolist()}
        return {effect: p}, dict(p), None
    if effect == "actuator_lag":
        p = {"bandwidth_hz": _log_uniform(rng, s["bandwidth_hz_log"])}
        return {effect: p}, dict(p), None
    if effect == "delay":
        stream = ("cabin", "actuator", "sledge")[int(rng.integers(3))]
        d = _uniform(rng, s["delay_s"])
        # the bridge delays by whole samples: the truth is what it does
        truth = {"stream": stream, "delay_s": round(d * fs_hz) / fs_hz}
        return {effect: {"stream": stream, "delay_s": d}}, truth, None
    if effect == "force_ripple":
        p = {"amplitude": _uniform(rng, s["amplitude"]), "phase_rad": _uniform(rng, s["phase_rad"]),
             "period_m": params_mod.load()["pmlsm.pole_pitch_m"]}
        return {effect: p}, dict(p), None
    if effect == "stiffness_nonlinearity":
        ratio = sign * _uniform(rng, s["cubic_ratio"])
        ref = float(s["reference_rad"])
        return {effect: {"cubic_ratio": ratio, "reference_rad": ref}}, \
            {"kappa_per_rad2": ratio / ref ** 2}, None
    if effect == "friction":
        p = {"torque_Nm": _log_uniform(rng, s["torque_Nm_log"]),
             "smoothing_rad_s": _log_uniform(rng, s["smoothing_rad_s_log"])}
        return {effect: p}, dict(p), None
    if effect == "sensor_misalignment":
        v = rng.normal(size=3)
        v *= _uniform(rng, s["angle_rad"]) / np.linalg.norm(v)
        return {effect: {"rpy_rad": v.tolist()}}, {"rpy_rad": v.tolist()}, None
    raise AssertionError(effect)


def draw_cases(cfg: dict, size: str, seed: int | None = None, fs_hz: float = 1000.0
               ) -> list[Case]:
    """The cases of one benchmark size, shuffled so that names tell nothing."""
    if size not in cfg["sizes"]:
        raise InputError(f"unknown benchmark size {size!r} (choose from "
                         f"{', '.join(cfg['sizes'])})")
    per_effect, n_none, n_pairs = cfg["sizes"][size]
    rng = np.random.default_rng(cfg["seed"] if seed is None else seed)
    plan = [[e] for e in EFFECT_NAMES for _ in range(per_effect)] + [[]] * n_none
    pairs = cfg["pairs"]["list"]
    plan += [list(pairs[k % len(pairs)]) for k in range(n_pairs)]
    order = rng.permutation(len(plan))
    cases = []
    for i, k in enumerate(order):
        case = Case(f"case_{i:03d}", int(rng.integers(1, 2**31 - 1)), label=list(plan[k]))
        for effect in plan[k]:
            eff, truth, change = _draw(effect, cfg["strength"][effect], rng, fs_hz)
            case.effects.update(eff)
            case.truth[effect] = truth
            if change is not None:
                case.param_change = change
        cases.append(case)
    return cases


# ---- making the recordings -----------------------------------------------------------
def plant_params(change: dict | None) -> params_mod.Params:
    """The plant's parameter set: config's, with a parameter_error case's change."""
    base = params_mod.load()
    if change is None:
        return base
    values = dict(base.values)
    v = list(values[change["key"]])
    v[change["axis"]] *= 1.0 + change["rel"]
    values[change["key"]] = v
    return params_mod.Params(values, f"{base.source} with {change['key']}"
                             f"[{change['axis']}] x {1 + change['rel']:.4f}")


def make_recording(case: Case, scenario_name: str, duration_s: float, path: Path) -> Path:
    from twin.tower.offline import write_scenario_mcap
    from twin.tower.scenario import load_scenario
    scenario = load_scenario(scenario_name).with_effects(case.effects, seed=case.seed)
    return write_scenario_mcap(scenario, duration_s, path, params=plant_params(case.param_change))


def _make(args) -> str:
    case, scenario, duration, path = args
    make_recording(case, scenario, duration, Path(path))
    return path


def _diagnose(path: str) -> dict:
    """A worker's whole knowledge: the recording's path."""
    from twin.gap import diagnose, read_gap_data
    t0 = time.perf_counter()
    result = diagnose(read_gap_data(path), params_mod.load()).to_dict()
    result["wall_s"] = time.perf_counter() - t0
    return result


# ---- scoring -------------------------------------------------------------------------
def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b)) if np.linalg.norm(b) > 0 \
        else float("inf")


def param_errors(effect: str, truth: dict, fitted: dict) -> dict[str, float]:
    """Relative errors of the fitted parameters that the 10 % bound applies to."""
    if effect == "parameter_error":
        t = np.array(truth["c_rel_change"] + truth["d_rel_change"])
        f = np.array(fitted["c_rel_change"] + fitted["d_rel_change"])
        k = int(np.argmax(np.abs(t)))
        name = ("c_alpha", "c_beta", "c_gamma", "d_alpha", "d_beta", "d_gamma")[k]
        return {f"{name}_change": abs(f[k] - t[k]) / abs(t[k])}
    if effect == "structural_mode":
        return {"f_hz": _rel(fitted["f_hz"], truth["f_hz"]),
                "zeta": _rel(fitted["zeta"], truth["zeta"]),
                "gain": _rel(abs(fitted["gain"]), truth["gain"])}
    if effect == "delay":
        if fitted["stream"] != truth["stream"]:
            return {"delay_s": float("inf")}
        return {"delay_s": _rel(fitted["delay_s"], truth["delay_s"])}
    if effect == "force_ripple":
        return {"amplitude": _rel(fitted["amplitude"], truth["amplitude"]),
                "phase_rad": _rel(fitted["phase_rad"], truth["phase_rad"])}
    if effect == "friction":
        return {"torque_Nm": _rel(fitted["torque_Nm"], truth["torque_Nm"])}
    if effect == "sensor_misalignment":
        return {"rpy_rad": _rel(fitted["rpy_rad"], truth["rpy_rad"])}
    key = {"actuator_lag": "bandwidth_hz", "stiffness_nonlinearity": "kappa_per_rad2"}[effect]
    return {key: _rel(fitted[key], truth[key])}


def verdict_label(effects: list[str]) -> str:
    return "+".join(sorted(effects)) if effects else "none"


def score(labels: dict[str, dict], results: dict[str, dict]) -> dict:
    """Compare the diagnoses with the labels (see the module docstring)."""
    rows, confusion = [], {}
    for name in sorted(labels):
        truth, res = labels[name], results[name]
        want = verdict_label(truth["label"])
        got = verdict_label(res["found"]) if res["verdict"] not in ("none", "unexplained") \
            else res["verdict"]
        confusion.setdefault(want, {}).setdefault(got, 0)
        confusion[want][got] += 1
        row = {"case": name, "truth": want, "verdict": got, "correct": want == got,
               "wall_s": res.get("wall_s"), "param_errors": {}}
        if want == got and truth["label"]:
            for effect in truth["label"]:
                row["param_errors"][effect] = param_errors(effect, truth["truth"][effect],
                                                           res["found_params"][effect])
        if truth["label"]:
            b, a = res["gap"]["excess_before"], res["gap"]["excess_after"]
            row["shrink"] = float(1.0 - max(a, 0.0) / b) if b > 0 else None
        rows.append(row)
    present = [r for r in rows if r["truth"] != "none"]
    single = [r for r in rows if r["truth"] in EFFECT_NAMES]
    errs = [max(v.values()) for r in rows for v in r["param_errors"].values()]
    shrinks = [r["shrink"] for r in present if r.get("shrink") is not None]
    walls = [r["wall_s"] for r in rows if r.get("wall_s") is not None]
    return {
        "cases": len(rows),
        "top1_accuracy": float(np.mean([r["correct"] for r in rows])),
        "top1_accuracy_single": float(np.mean([r["correct"] for r in single])) if single else None,
        "none_claimed_when_present": sum(r["verdict"] == "none" for r in present),
        "params_within_10pct": (float(np.mean([e <= PARAM_TOLERANCE for e in errs]))
                                if errs else None),
        "param_error_median": float(np.median(errs)) if errs else None,
        "param_error_max": float(np.max(errs)) if errs else None,
        "median_shrink_present": float(np.median(shrinks)) if shrinks else None,
        "diagnosis_wall_s_median": float(np.median(walls)) if walls else None,
        "confusion": confusion,
        "rows": rows,
    }


def run_benchmark(size: str, out_dir: str | Path, jobs: int | None = None,
                  seed: int | None = None, config_path: str | Path | None = None,
                  log=print) -> dict:
    """Generate, diagnose blind, then score (the module docstring)."""
    cfg = load_benchmark_config(config_path)
    out = Path(out_dir)
    rec_dir, label_dir, diag_dir = out / "recordings", out / "labels", out / "diagnoses"
    for d in (rec_dir, label_dir, diag_dir):
        d.mkdir(parents=True, exist_ok=True)
    cases = draw_cases(cfg, size, seed)
    label_file = label_dir / "labels.json"
    label_file.write_text(json.dumps({c.name: asdict(c) for c in cases}, indent=1))
    jobs = jobs or min(len(cases), os.cpu_count() or 1)
    t0 = time.perf_counter()
    paths = [str(rec_dir / f"{c.name}.mcap") for c in cases]
    with ProcessPoolExecutor(jobs) as pool:
        list(pool.map(_make, [(c, cfg["scenario"], cfg["duration_s"], p)
                              for c, p in zip(cases, paths, strict=True)]))
    t_gen = time.perf_counter() - t0
    log(f"{len(cases)} recordings of {cfg['duration_s']:.0f} s in {t_gen:.0f} s")
    del cases  # from here on nothing knows the labels until they are read back
    t0 = time.perf_counter()
    with ProcessPoolExecutor(jobs) as pool:
        for path, result in zip(paths, pool.map(_diagnose, paths), strict=True):
            (diag_dir / (Path(path).stem + ".json")).write_text(json.dumps(result))
            log(f"{Path(path).stem}: {result['verdict']} ({result['wall_s']:.1f} s)")
    t_diag = time.perf_counter() - t0
    labels = json.loads(label_file.read_text())
    results = {p.stem: json.loads(p.read_text()) for p in diag_dir.glob("*.json")}
    summary = score(labels, results)
    summary.update({"size": size, "jobs": jobs, "generate_s": t_gen, "diagnose_s": t_diag,
                    "scenario": cfg["scenario"], "duration_s": cfg["duration_s"],
                    "out": str(out)})
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
