"""The blind check of the gap diagnosis (``twin gap benchmark``): running and scoring.

Emulator recordings of one scenario on the chosen plant (``--plant mujoco``, the
default: :mod:`twin.tower.mujoco_plant`, which shares no code with the twin's
equations; or ``native``), each with hidden effects drawn by
:mod:`twin.gap.accuracy_cases`, are written as MCAP files; their labels go to a file
apart. The diagnosis then runs on the recordings alone, in worker processes that get
nothing but the path; only after every diagnosis is written are the labels read and
compared: confusion matrix, top-1 accuracy, ``none`` claimed where an effect is
present, the error of the fitted effect parameters, out-of-library cases found
``unexplained`` at the right place, diagnoses whose parameters leave their physical
range, and the median held-out shrink of the gap.
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict
from pathlib import Path

import numpy as np

from twin import params as params_mod
from twin.blas import limit_blas_threads
from twin.gap.accuracy_cases import (
    BEARING_KEYS,
    UNEXPLAINED,
    Case,
    case_scenario,
    check_plant,
    draw_cases,
    load_benchmark_config,
    mount_mode_hz,
    plant_params,
    signature_place,
)
from twin.gap.effects import EFFECT_NAMES

PARAM_TOLERANCE = 0.10  # the bound on the fitted effect parameters
MISSING_POLE_TOLERANCE = 0.10  # the black-box model's nearest pole against the truth f_hz
ERROR = "error"  # the verdict of a diagnosis that failed

__all__ = ["Case", "draw_cases", "load_benchmark_config", "plant_params", "run_benchmark",
           "score"]


# ---- making the recordings -----------------------------------------------------------
def make_recording(case: Case, cfg: dict, plant: str, path: Path, write: bool = True
                   ) -> dict:
    """Write a case's recording (unless ``write`` is False: it is there already); return
    its truth as completed at labelling time (an out-of-library effect's place, from the
    plant run once more without it)."""
    from twin.tower.mujoco_model import modal_mass_kg
    from twin.tower.offline import write_scenario_mcap
    scenario = case_scenario(case, cfg["scenario"], plant)
    params = plant_params(case.param_change)
    if write:
        write_scenario_mcap(scenario, cfg["duration_s"], path, params=params)
    truth = dict(case.truth)
    mass = modal_mass_kg(scenario) if plant == "mujoco" else None
    if mass is not None and "structural_mode" in truth:  # a body that pushes back
        truth["structural_mode"] = {**truth["structural_mode"], "mass_kg": mass}
    if UNEXPLAINED in truth:
        truth[UNEXPLAINED] = {**truth[UNEXPLAINED], **_effect_place(case, cfg, plant, path),
                              "mode_f_hz": mount_mode_hz(scenario, params)}
    return truth


def _effect_place(case: Case, cfg: dict, plant: str, path: Path) -> dict:
    """Where an out-of-library effect lies in the gap: the change it makes to the
    twin's residual, between the recording and the plant run once more without it
    (same seed). The residual's, not the cabin's: the effect moves the reported forces
    and the sledge IMU too, and the twin, driven by them, moves with them (with play
    in a mount that took az from the fourth axis to the first)."""
    import tempfile

    from twin.gap.data import read_gap_data
    from twin.gap.replay import replay
    from twin.gap.settings import load_settings
    from twin.gap.spectra import noise_floor_psd
    from twin.tower.offline import write_scenario_mcap
    twin_params, gap = params_mod.load(), load_settings()
    data = read_gap_data(str(path))
    with tempfile.TemporaryDirectory(prefix="twin-gap-label-") as tmp:
        other = Path(tmp) / "without.mcap"
        write_scenario_mcap(case_scenario(case, cfg["scenario"], plant, False),
                            cfg["duration_s"], other, params=plant_params(case.param_change))
        without = read_gap_data(str(other))
    noise_f, noise_S = noise_floor_psd(data, twin_params, gap)  # the twin's, as it sees it
    return signature_place(replay(data, twin_params).residual,
                           replay(without, twin_params).residual, noise_f, noise_S,
                           data.fs_hz, gap)


def _make(args) -> tuple[str, dict, float]:
    case, cfg, plant, path, write = args
    t0 = time.perf_counter()
    truth = make_recording(case, cfg, plant, Path(path), write)
    return case.name, truth, time.perf_counter() - t0


def _diagnose(path: str) -> dict:
    """A worker's whole knowledge: the recording's path. A diagnosis that fails is a
    result (``verdict`` "error", scored wrong), not the end of the run."""
    import traceback

    from twin.gap import diagnose, read_gap_data
    t0 = time.perf_counter()
    try:
        result = diagnose(read_gap_data(path), params_mod.load()).to_dict()
    except Exception as exc:  # every other case must still be diagnosed and scored
        result = {"verdict": ERROR, "found": [], "error": f"{type(exc).__name__}: {exc}",
                  "traceback": traceback.format_exc()}
    result["wall_s"] = time.perf_counter() - t0
    return result


# ---- scoring -------------------------------------------------------------------------
def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b)) if np.linalg.norm(b) > 0 \
        else float("inf")


def parameter_change_error(truth: dict, fitted: dict) -> tuple[dict[str, float], str | None]:
    """({drawn key: |fitted change - true change| / |true change|}, None), or ({}, why
    there is no score): the drawn key is not among the diagnosis's ``changes`` (it does
    not re-fit it) or not identifiable. Without ``changes`` a bearing key's change is
    read from ``c_rel_change`` / ``d_rel_change``."""
    name, true = truth["name"], truth["change"]
    changes = fitted.get("changes")
    if changes is None:
        if truth["key"] not in BEARING_KEYS:
            return {}, "not re-fittable"
        rel = fitted["c_rel_change" if truth["key"] == BEARING_KEYS[0] else "d_rel_change"]
        return {name: abs(rel[truth["index"]] * truth["twin"] - true) / abs(true)}, None
    entry = changes.get(name)
    if entry is None:
        return {}, "not re-fittable"
    if not entry.get("identifiable", True):
        return {}, "not identifiable"
    return {name: abs(entry["change"] - true) / abs(true)}, None


def param_errors(effect: str, truth: dict, fitted: dict) -> dict[str, float]:
    """Relative errors of the fitted parameters that the 10 % bound applies to (library
    effects on the car; parameter_error: :func:`parameter_change_error`)."""
    if effect == "parameter_error":
        return parameter_change_error(truth, fitted)[0]
    if effect == "structural_mode":
        out = {"f_hz": _rel(fitted["f_hz"], truth["f_hz"]),
               "zeta": _rel(fitted["zeta"], truth["zeta"]),
               "gain": _rel(abs(fitted["gain"]), truth["gain"])}
        if "mass_kg" in truth:  # the MuJoCo plant's modal body
            out["mass_kg"] = _rel(fitted["mass_kg"], truth["mass_kg"])
        return out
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


def place_check(truth: dict, result: dict) -> dict:
    """An out-of-library case's place: the diagnosis's first ``where`` cell on the truth
    axis, with the truth f_hz in its band widened by one band each side; and, when the
    diagnosis reports a black-box ``missing`` model, whether its nearest pole is within
    10 % of f_hz (and of the plant's mount mode, ``mode_f_hz``) and its input the
    effect's actuator."""
    where = result.get("where") or []
    out = {"axis": None, "band_hz": None, "axis_ok": False, "band_ok": False}
    if where:
        w = where[0]
        ratio = w["f_hi_hz"] / w["f_lo_hz"]
        lo, hi = w["f_lo_hz"] / ratio, w["f_hi_hz"] * ratio
        out.update(axis=w["axis"], band_hz=[w["f_lo_hz"], w["f_hi_hz"]],
                   axis_ok=w["axis"] == truth["axis"], band_ok=lo <= truth["f_hz"] <= hi)
    out["ok"] = out["axis_ok"] and out["band_ok"]
    missing = result.get("missing")
    if missing:
        poles = [p["f_hz"] for p in missing.get("poles") or []]
        out["missing"] = {
            **_nearest_pole(poles, truth["f_hz"], ""),
            **_nearest_pole(poles, truth.get("mode_f_hz"), "_mode"),
            "input": missing.get("input"),
            "input_ok": missing.get("input") == f"f{truth['params']['actuator']}"}
    return out


def _nearest_pole(poles: list[float], f_hz: float | None, suffix: str) -> dict:
    """The pole nearest ``f_hz`` and whether it lies within 10 % of it."""
    if f_hz is None:
        return {}
    near = min(poles, key=lambda f: abs(f - f_hz)) if poles else None
    return {f"nearest_pole{suffix}_hz": near,
            f"pole{suffix}_ok": near is not None
            and abs(near - f_hz) <= MISSING_POLE_TOLERANCE * f_hz}


def physical_range_check(results: dict[str, dict]) -> tuple[dict[str, list[str]] | None, str]:
    """Per diagnosis, the found effects' parameters outside their physical range
    (:func:`twin.gap.physical.out_of_range`), or None with a note when that module is
    not there."""
    try:
        from twin.gap.physical import out_of_range
    except ImportError as exc:
        return None, f"not counted: twin.gap.physical.out_of_range is not available ({exc})"
    from twin.gap.settings import load_settings
    settings = load_settings()
    out = {}
    for name, res in results.items():
        out[name] = [f"{effect}: {msg}" for effect in res["found"]
                     for msg in out_of_range(effect, res["found_params"][effect], settings)]
    return out, "twin.gap.physical.out_of_range"


def verdict_label(effects: list[str]) -> str:
    return "+".join(sorted(effects)) if effects else "none"


def case_kind(label: dict) -> str:
    """"out_of_library", "inertial" (a parameter_error off the bearing) or "library"."""
    if UNEXPLAINED in label["label"]:
        return "out_of_library"
    pe = label["truth"].get("parameter_error")
    return "inertial" if pe is not None and pe["key"] not in BEARING_KEYS else "library"


def score_row(name: str, label: dict, res: dict) -> dict:
    """One case's row: verdict against the label, parameter errors (or why there are
    none), an out-of-library case's place, the held-out shrink."""
    want = verdict_label(label["label"])
    got = verdict_label(res["found"]) if res["verdict"] not in ("none", UNEXPLAINED, ERROR) \
        else res["verdict"]
    kind = case_kind(label)
    row = {"case": name, "kind": kind, "truth": want, "verdict": got, "correct": want == got,
           "wall_s": res.get("wall_s"), "param_errors": {}, "param_notes": {}}
    if kind == "out_of_library":
        row["place"] = place_check(label["truth"][UNEXPLAINED], res)
        row["correct"] = want == got and row["place"]["ok"]
    elif want == got:
        for effect in label["label"]:
            truth, fitted = label["truth"][effect], res["found_params"][effect]
            if effect == "parameter_error":
                errs, note = parameter_change_error(truth, fitted)
                if note is not None:
                    row["param_notes"][effect] = note
            else:
                errs = param_errors(effect, truth, fitted)
            if errs:
                row["param_errors"][effect] = errs
    if label["label"] and res["verdict"] != ERROR:
        b, a = res["gap"]["excess_before"], res["gap"]["excess_after"]
        row["shrink"] = float(1.0 - max(a, 0.0) / b) if b > 0 else None
    return row


def _mean(rows: list[dict], key) -> float | None:
    return float(np.mean([key(r) for r in rows])) if rows else None


def _out_of_library_summary(rows: list[dict]) -> dict:
    ool = [r for r in rows if r["kind"] == "out_of_library"]
    miss = [r["place"]["missing"] for r in ool if "missing" in r["place"]]
    return {"cases": len(ool), "correct": sum(r["correct"] for r in ool),
            "verdict_unexplained": sum(r["verdict"] == UNEXPLAINED for r in ool),
            "axis_right": sum(r["place"]["axis_ok"] for r in ool),
            "band_right": sum(r["place"]["band_ok"] for r in ool),
            "missing_reported": len(miss),
            "missing_pole_within_10pct": sum(m["pole_ok"] for m in miss),
            "missing_pole_within_10pct_of_mode": sum(m.get("pole_mode_ok", False)
                                                     for m in miss),
            "missing_input_right": sum(m["input_ok"] for m in miss)}


def score(labels: dict[str, dict], results: dict[str, dict], plant: str | None = None
          ) -> dict:
    """Compare the diagnoses with the labels (see the module docstring)."""
    rows = [score_row(name, labels[name], results[name]) for name in sorted(labels)]
    confusion: dict = {}
    for r in rows:
        confusion.setdefault(r["truth"], {}).setdefault(r["verdict"], 0)
        confusion[r["truth"]][r["verdict"]] += 1
    present = [r for r in rows if r["truth"] != "none"]
    single = [r for r in rows if r["truth"] in EFFECT_NAMES]
    errs = [max(v.values()) for r in rows for v in r["param_errors"].values()]
    notes = [n for r in rows for n in r["param_notes"].values()]
    shrinks = [r["shrink"] for r in present
               if r["kind"] != "out_of_library" and r.get("shrink") is not None]
    walls = [r["wall_s"] for r in rows if r.get("wall_s") is not None]
    violations, physical_note = physical_range_check(results)
    for r in rows:
        r["physical_range"] = None if violations is None else violations[r["case"]]
    return {
        "plant": plant,
        "cases": len(rows),
        "cases_by_kind": {k: sum(r["kind"] == k for r in rows)
                          for k in ("library", "inertial", "out_of_library")},
        "top1_accuracy": _mean(rows, lambda r: r["correct"]),
        "top1_accuracy_single": _mean(single, lambda r: r["correct"]),
        "top1_accuracy_inertial": _mean([r for r in rows if r["kind"] == "inertial"],
                                        lambda r: r["correct"]),
        "none_claimed_when_present": sum(r["verdict"] == "none" for r in present),
        "diagnosis_errors": sum(r["verdict"] == ERROR for r in rows),
        "params_within_10pct": (float(np.mean([e <= PARAM_TOLERANCE for e in errs]))
                                if errs else None),
        "params_scored": len(errs),
        "params_not_scored": {n: notes.count(n) for n in sorted(set(notes))},
        "param_error_median": float(np.median(errs)) if errs else None,
        "param_error_max": float(np.max(errs)) if errs else None,
        "out_of_library": _out_of_library_summary(rows),
        "physical_range_violations": (None if violations is None
                                      else sum(bool(v) for v in violations.values())),
        "physical_range_note": physical_note,
        "median_shrink_present": float(np.median(shrinks)) if shrinks else None,
        "diagnosis_wall_s_median": float(np.median(walls)) if walls else None,
        "confusion": confusion,
        "rows": rows,
    }


# ---- the run -------------------------------------------------------------------------
def _generate(cases: list[Case], cfg: dict, plant: str, rec_dir: Path, jobs: int, log,
              kept: frozenset[str] = frozenset()) -> dict[str, dict]:
    """Write every case's recording but those ``kept`` (progress logged as each is
    done); the truths as completed at labelling time, by case name."""
    t0 = time.perf_counter()
    truths = {}
    log(f"[{0:6.0f} s] recording 0/{len(cases)}: {jobs} at a time")  # N before the first
    with ProcessPoolExecutor(jobs, initializer=limit_blas_threads) as pool:
        futures = [pool.submit(_make, (c, cfg, plant, str(rec_dir / f"{c.name}.mcap"),
                                       c.name not in kept)) for c in cases]
        for done, fut in enumerate(as_completed(futures), 1):
            name, truth, wall = fut.result()
            truths[name] = truth
            log(f"[{time.perf_counter() - t0:6.0f} s] recording {done}/{len(cases)} "
                f"{'labelled' if name in kept else 'written'}: {name} ({wall:.0f} s)")
    return truths


def _diagnose_all(paths: list[str], diag_dir: Path, jobs: int, log) -> None:
    t0 = time.perf_counter()
    log(f"[{0:6.0f} s] diagnosis 0/{len(paths)}: {jobs} at a time")
    with ProcessPoolExecutor(jobs, initializer=limit_blas_threads) as pool:
        futures = {pool.submit(_diagnose, p): p for p in paths}
        for done, fut in enumerate(as_completed(futures), 1):
            stem, result = Path(futures[fut]).stem, fut.result()
            (diag_dir / f"{stem}.json").write_text(json.dumps(result))
            log(f"[{time.perf_counter() - t0:6.0f} s] diagnosis {done}/{len(paths)}: "
                f"{stem}: {result['verdict']} ({result['wall_s']:.1f} s)")


def _label(case: Case, plant: str, cfg: dict) -> dict:
    """A case's label without its truth: what its recording was made from."""
    drawn = {k: v for k, v in asdict(case).items() if k != "truth"}
    return {**drawn, "plant": plant,
            "recording": {"scenario": cfg["scenario"], "duration_s": cfg["duration_s"]}}


def _reusable(label_file: Path, cases: list[Case], plant: str, cfg: dict, rec_dir: Path
              ) -> set[str]:
    """The cases drawn exactly as in the stored labels, on the same plant, scenario and
    duration, whose recording is on disk (their truths are completed anew)."""
    if not label_file.exists():
        return set()
    stored = json.loads(label_file.read_text())
    keep = set()
    for c in cases:
        old = {k: v for k, v in stored.get(c.name, {}).items() if k != "truth"}
        if old == json.loads(json.dumps(_label(c, plant, cfg))) \
                and (rec_dir / f"{c.name}.mcap").exists():
            keep.add(c.name)
    return keep


def run_benchmark(size: str, out_dir: str | Path, jobs: int | None = None,
                  seed: int | None = None, config_path: str | Path | None = None,
                  log=print, plant: str | None = None, reuse: bool = False) -> dict:
    """Generate, diagnose blind, then score (the module docstring). ``plant``: "mujoco"
    or "native" (default: the config's ``plant``). With ``reuse`` the recordings of an
    earlier run in ``out_dir`` whose case is drawn exactly as now (effects, strengths,
    seed, plant, scenario, duration) are diagnosed again instead of being made anew; the
    plant's code is taken to be unchanged since."""
    cfg = load_benchmark_config(config_path)
    plant = check_plant(plant or cfg["plant"])
    out = Path(out_dir)
    rec_dir, label_dir, diag_dir = out / "recordings", out / "labels", out / "diagnoses"
    label_file = label_dir / "labels.json"
    cases = draw_cases(cfg, size, plant, seed)
    kept = _reusable(label_file, cases, plant, cfg, rec_dir) if reuse else set()
    for d in (rec_dir, label_dir, diag_dir):
        d.mkdir(parents=True, exist_ok=True)
    for old in diag_dir.glob("*.json"):
        old.unlink()
    jobs = jobs or min(len(cases), os.cpu_count() or 1)
    log(f"gap benchmark '{size}' on the {plant} plant: {len(cases)} recordings of "
        f"{cfg['duration_s']:.0f} s ({len(kept)} reused), {jobs} jobs")
    t0 = time.perf_counter()
    truths = _generate(cases, cfg, plant, rec_dir, jobs, log, frozenset(kept))
    labels = {c.name: {**_label(c, plant, cfg), "truth": truths[c.name]} for c in cases}
    label_file.write_text(json.dumps(labels, indent=1))
    t_gen = time.perf_counter() - t0
    log(f"{len(cases)} recordings in {t_gen:.0f} s")
    paths = [str(rec_dir / f"{c.name}.mcap") for c in cases]
    del cases, truths, labels  # from here on nothing knows the labels until read back
    t0 = time.perf_counter()
    _diagnose_all(paths, diag_dir, jobs, log)
    t_diag = time.perf_counter() - t0
    labels = json.loads(label_file.read_text())
    results = {p.stem: json.loads(p.read_text()) for p in diag_dir.glob("*.json")}
    summary = score(labels, results, plant)
    summary.update({"size": size, "jobs": jobs, "generate_s": t_gen, "diagnose_s": t_diag,
                    "scenario": cfg["scenario"], "duration_s": cfg["duration_s"],
                    "out": str(out)})
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
