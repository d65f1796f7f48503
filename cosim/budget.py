"""The answer's error budget, from the committed studies: the mesh error measured per level, what a
change of numerics may cost within it (docs/accuracy.md), and the flow model's error against the 3D reference
(docs/model_reference.md).

These read the studies' tables (``ACCURACY_CSV``, written by ``cosim accuracy`` / scripts/accuracy_vs_cost.py;
``MODEL_REFERENCE_CSV``, written by scripts/model_reference.py); they run nothing, so results, figures and
tests can ask them cheaply.
"""

from __future__ import annotations

import csv
from pathlib import Path

from .choices import RANS_MODELS

__all__ = ["OUTPUTS", "ACCURACY_CSV", "MODEL_REFERENCE_CSV", "NUMERICS_SHARE", "BANDED", "mesh_errors",
           "accuracy_band", "mesh_band", "model_errors", "model_band", "flow_choice", "wedge_solver", "choice_label",
           "DEFAULT_BAND", "DEFAULT_BAND_PH", "model_choices", "default_choice", "stage_bands", "error_budget",
           "BUDGET_COLUMNS",
           "DOMAIN_CSV", "numerics_budget", "richardson"]

OUTPUTS = ("radius_fsi_mm", "far", "flow_rate_fsi_m3s", "max_velocity_fsi_ms", "drag_fsi_n")

#: The accuracy study's table (docs/accuracy.md); absent in an installed package without the repository.
ACCURACY_CSV = Path(__file__).resolve().parents[1] / "benchmarks" / "accuracy_vs_cost.csv"
#: The flow model study's table: the 3D reference and the wedge's models on the rigid swollen gel.
MODEL_REFERENCE_CSV = ACCURACY_CSV.with_name("model_reference.csv")
#: The domain-length study's table (scripts/domain_length.py): one pipe length halved or doubled.
DOMAIN_CSV = ACCURACY_CSV.with_name("domain_length.csv")
#: A change of numerics may move a result by at most this share of the mesh error measured at its level.
NUMERICS_SHARE = 0.1
#: The outputs a stage's error bands are given for: the FSI radius (relative) and FAR (absolute).
BANDED = ("radius_fsi_mm", "far")


def mesh_errors(level: str | None, path: Path = ACCURACY_CSV) -> dict[str, list[float]]:
    """The mesh errors the accuracy study measured at ``level`` (both sides refined together, the committed
    coupling tolerance), per output, one entry per stage that has a Richardson extrapolation: relative
    errors, except ``far`` (a percentage difference of two areas, which passes through zero near
    closure), whose error is absolute. Empty where the study has no such level or no table."""
    out: dict[str, list[float]] = {k: [] for k in OUTPUTS}
    try:
        with open(path, newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if r.get("study") == "both" and r.get("fluid_level") == level
                    and r.get("solid_level") == level and r.get("tolerance") and float(r["tolerance"]) == 1e-4]
        for r in rows:
            for k in OUTPUTS:
                if not r.get(f"{k}_extrapolated"):
                    continue
                if k == "far":
                    out[k].append(abs(float(r[k]) - float(r[f"{k}_extrapolated"])))
                else:
                    out[k].append(abs(float(r[f"{k}_err_extrapolated"])))
    except (OSError, ValueError, KeyError):
        return {}
    return {k: v for k, v in out.items() if v}


def accuracy_band(level: str | None, path: Path = ACCURACY_CSV) -> float | None:
    """The largest relative error of the FSI radius against its Richardson extrapolation that the accuracy
    study measured at mesh ``level``, or None where it has none (``mesh_band``'s radius)."""
    return (mesh_band(level, path) or {}).get("radius_fsi_mm")


def mesh_band(level: str | None, path: Path = ACCURACY_CSV) -> dict[str, float] | None:
    """The largest mesh error the accuracy study measured at ``level`` over its stages, per output of
    ``BANDED`` (relative; ``far`` absolute), or None where it has none."""
    errs = mesh_errors(level, path)
    band = {k: max(errs[k]) for k in BANDED if errs.get(k)}
    return band or None


def flow_choice(model: str, regime: str, intensity: float | None = None) -> tuple[str, str, float | None]:
    """A flow choice as the study names it: (model, regime, inlet turbulence intensity), the intensity only for a
    RANS model (cosim.choices.RANS_MODELS: the others have no inlet turbulence to choose)."""
    return model, regime, (float(intensity) if intensity is not None and model in RANS_MODELS else None)


def wedge_solver(model: str, regime: str, intensity: float | None = None) -> str:
    """The solver name of the study's wedge row for a flow choice ("wedge simpleFoam kOmegaSSTLM Tu 0.01");
    ``_wedge_kind`` reads it back."""
    m, r, tu = flow_choice(model, regime, intensity)
    app = "pimpleFoam" if r == "time-averaged" else "simpleFoam"
    return f"wedge {app} {m}" + ("" if tu is None else f" Tu {tu:g}")


def _wedge_kind(solver: str) -> tuple[str, str, float | None] | None:
    """The flow choice of a wedge row's solver name (``wedge_solver``: model, regime, intensity), None for a 3D
    row."""
    parts = solver.split()
    if len(parts) not in (3, 5) or parts[0] != "wedge" or (len(parts) == 5 and parts[3] != "Tu"):
        return None
    regime = "time-averaged" if parts[1] == "pimpleFoam" else "steady"
    return flow_choice(parts[2], regime, float(parts[4]) if len(parts) == 5 else None)


def choice_label(model: str, regime: str, intensity: float | None = None) -> str:
    """A flow choice in words: "kOmegaSSTLM steady, Tu 1%"."""
    m, r, tu = flow_choice(model, regime, intensity)
    return f"{m} {r}" + ("" if tu is None else f", Tu {100 * tu:g}%")


def _distances(model: str, regime: str, intensity: float | None, rows: list[dict], pH: str | None
               ) -> dict[str, list[tuple[float, float]]]:
    """Per output, one (distance from the 3D reference, the reference's own uncertainty) per pH of the study
    where the choice has a wedge row: flow rate and radius relative, FAR absolute."""
    rows = [r for r in rows if r.get("inlet_pressure_pa") and r.get("far")]
    out: dict[str, list[tuple[float, float]]] = {"flow_rate_fsi_m3s": [], "radius_fsi_mm": [], "far": []}
    want = flow_choice(model, regime, intensity)
    refs = {r["pH"]: r for r in rows if r["solver"] == "3D pimpleFoam" and r["level"] == "ref2"}
    for r in rows:
        ref = refs.get(r["pH"])
        if _wedge_kind(r["solver"]) != want or ref is None or (pH is not None and r["pH"] != pH):
            continue
        q, q_ref = float(r["flow_rate_m3s"]), float(ref["flow_rate_m3s"])
        rad, rad_ref = float(r["radius_fsi_mm"]), float(ref["radius_fsi_mm"])
        out["flow_rate_fsi_m3s"].append(
            (abs(q - q_ref) / abs(q_ref),
             (_number(ref, "flow_rate_mesh_error") + _number(ref, "flow_rate_stderr")) / abs(q_ref)))
        out["radius_fsi_mm"].append((abs(rad - rad_ref) / rad_ref, _number(ref, "radius_fsi_mesh_error") / rad_ref))
        out["far"].append((abs(float(r["far"]) - float(ref["far"])), _number(ref, "far_mesh_error")))
    return out


def model_errors(model: str, regime: str, path: Path | None = MODEL_REFERENCE_CSV, *, rows: list[dict] | None = None,
                 pH: str | None = None, intensity: float | None = None) -> dict[str, list[float]]:
    """The flow model's error against the 3D reference, per output, one entry per pH of the study (or of
    ``pH`` alone): the wedge answer's distance from the 3D run on its finer level plus that run's own
    uncertainty (its two-level mesh error and its window's standard error). ``flow_rate_fsi_m3s`` and
    ``radius_fsi_mm`` relative, ``far`` absolute. The study loads the rigid gel one way, so these are the
    errors of the loads, carried to the gel's response. Empty where the study has no such wedge row, or no 3D
    row at its pH. ``rows``: the study's table already read (instead of ``path``); ``intensity``: a RANS
    model's inlet turbulence intensity (the study names each one it ran)."""
    try:
        d = _distances(model, regime, intensity, _read(path) if rows is None else rows, pH)
    except (KeyError, ValueError):
        return {}
    return {k: [a + b for a, b in v] for k, v in d.items() if v}


def _number(row: dict, key: str) -> float:
    """A table cell as a number, 0 where it is empty (an uncertainty the study did not estimate)."""
    return float(row[key]) if row.get(key) else 0.0


def model_band(model: str | None, regime: str | None, path: Path = MODEL_REFERENCE_CSV,
               intensity: float | None = None) -> dict[str, float] | None:
    """The largest error of the flow ``model`` in ``regime`` (a RANS model at inlet ``intensity``) against the 3D
    reference over the study's pH values, per output of ``BANDED`` (``model_errors``), or None where the study
    has not compared it."""
    if model is None or regime is None:
        return None
    errs = model_errors(model, regime, path, intensity=intensity)
    band = {k: max(errs[k]) for k in BANDED if errs.get(k)}
    return band or None


#: The band the default flow choice keeps to the 3D reference at every pH the study ran, beyond the reference's
#: own uncertainty (what it cannot certify): the flow rate within 3% (relative) and the FAR within half a point
#: of the open area (absolute; a quarter of the FSI effect at pH 4.15). docs/model_reference.md, "The default".
DEFAULT_BAND = {"flow_rate_fsi_m3s": 0.03, "far": 0.005}
#: The pH values at which the default flow choice must keep ``DEFAULT_BAND``: the study's two 3D cases.
DEFAULT_BAND_PH = ("4.15", "5.6")


def _at_valve_drive(row: dict) -> bool:
    """A row of the study at the valve's 2000 Pa drive (not one of its 20 Pa checks), with a FAR."""
    return bool(row.get("far")) and row.get("inlet_pressure_pa") not in (None, "") \
        and float(row["inlet_pressure_pa"]) >= 1000


def model_choices(path: Path | None = MODEL_REFERENCE_CSV, *, rows: list[dict] | None = None) -> list[dict]:
    """Each flow choice the study ran on the wedge at 2000 Pa, cheapest first: ``model``, ``regime``,
    ``intensity``, ``label``, ``cost_s`` (the wedge runs' CPU time summed over ``DEFAULT_BAND_PH``), ``excess``
    (per output of ``DEFAULT_BAND``, the largest distance from the 3D reference beyond its uncertainty over those
    pH values) and ``within`` (True when it ran at every one of them and keeps ``DEFAULT_BAND`` there)."""
    rows = _read(path) if rows is None else rows
    kinds: dict[tuple, float] = {}
    ran: dict[tuple, set] = {}
    for r in rows:
        kind = _wedge_kind(r.get("solver", ""))
        if kind is None or r.get("pH") not in DEFAULT_BAND_PH or not _at_valve_drive(r):
            continue
        kinds[kind] = kinds.get(kind, 0.0) + (_number(r, "cpu_s") or _number(r, "wall_s"))
        ran.setdefault(kind, set()).add(r["pH"])
    out = []
    for kind, cost in kinds.items():
        d = _distances(*kind, rows, None)
        excess = {k: max(a - b for a, b in d[k]) for k in DEFAULT_BAND if d.get(k)}
        within = ran[kind] == set(DEFAULT_BAND_PH) and all(
            k in excess and excess[k] <= band for k, band in DEFAULT_BAND.items())
        out.append({"model": kind[0], "regime": kind[1], "intensity": kind[2], "label": choice_label(*kind),
                    "cost_s": cost, "excess": excess, "within": within})
    return sorted(out, key=lambda c: c["cost_s"])


def default_choice(path: Path | None = MODEL_REFERENCE_CSV) -> dict | None:
    """The cheapest flow choice within ``DEFAULT_BAND`` at every pH of the study (``model_choices``), None where
    no choice is (or there is no study)."""
    return next((c for c in model_choices(path) if c["within"]), None)


def stage_bands(row: dict, level: str | None, device: str = "coated-sphere") -> dict[str, dict[str, float] | None]:
    """A stage row's error bands: ``mesh_band`` at the mesh ``level`` and ``model_band`` of its flow model,
    regime and inlet intensity (both None for a stage without FSI, and for a device other than the coated
    sphere, on which the studies measured them)."""
    if row.get("radius_fsi_mm") is None or device != "coated-sphere":
        return {"mesh_band": None, "model_band": None}
    return {"mesh_band": mesh_band(level), "model_band": model_band(row.get("flow_model"), row.get("flow_regime"),
                                                                    intensity=row.get("flow_inlet_intensity"))}


#: The columns of the error budget's rows (``error_budget``): errors of radius and flow rate relative, of FAR
#: absolute (a fraction of the open area), the cost in seconds of the computation that carries the choice.
BUDGET_COLUMNS = ("pH", "source", "choice", "radius_fsi_error", "far_error", "flow_rate_error", "cost_s", "basis")


def _read(path: Path) -> list[dict]:
    try:
        with open(path, newline="") as fh:
            return list(csv.DictReader(fh))
    except OSError:
        return []


def error_budget(accuracy: Path = ACCURACY_CSV, domain: Path = DOMAIN_CSV,
                 model: Path = MODEL_REFERENCE_CSV) -> list[dict]:
    """The answer's error budget from the committed studies, one row per (pH, source, choice): what each
    choice of the mesh level, the coupling tolerance, the pipe's length and the flow model costs in
    accuracy (``BUDGET_COLUMNS``) and in time. Mesh: the level against the Richardson extrapolation;
    coupling tolerance: against the 1e-4 row; domain: the change when one length is halved or doubled; flow
    model: the wedge model against the 3D reference (``model_errors``: distance plus the reference's own
    uncertainty), and the reference's own uncertainty as a row of its own."""
    rows = _mesh_and_tolerance(_read(accuracy)) + _domain(_read(domain)) + _models(_read(model))
    return sorted(rows, key=lambda r: (float(r["pH"]), r["source"], float(r["cost_s"] or 0.0)))


def _budget_row(pH, source, choice, radius, far, flow, cost, basis) -> dict:
    return dict(zip(BUDGET_COLUMNS, (float(pH), source, choice, radius, far, flow, cost, basis), strict=True))


def _mesh_and_tolerance(rows: list[dict]) -> list[dict]:
    out = []
    base = {r["stage"]: r for r in rows if r["study"] == "tolerance" and r["tolerance"] and
            float(r["tolerance"]) == 1e-4}
    for r in rows:
        cost = float(r["wall_time_s"]) if r.get("wall_time_s") else None
        if r["study"] == "both" and float(r["tolerance"]) == 1e-4 and r.get("radius_fsi_mm_extrapolated"):
            far = abs(float(r["far"]) - float(r["far_extrapolated"])) if r.get("far_extrapolated") else None
            out.append(_budget_row(r["pH"], "mesh", r["fluid_level"], _magnitude(r, "radius_fsi_mm_err_extrapolated"),
                                   far, _magnitude(r, "flow_rate_fsi_m3s_err_extrapolated"), cost,
                                   "against the three-level Richardson extrapolation (outlet transfer)"))
        elif r["study"] == "tolerance" and r["stage"] in base and float(r["tolerance"]) != 1e-4:
            b = base[r["stage"]]
            out.append(_budget_row(r["pH"], "coupling tolerance", f"{float(r['tolerance']):g}",
                                   _rel(r, b, "radius_fsi_mm"), abs(float(r["far"]) - float(b["far"])),
                                   _rel(r, b, "flow_rate_fsi_m3s"), cost,
                                   f"against tolerance 1e-4, {b['fluid_level']}"))
    return out


def _magnitude(row: dict, key: str) -> float | None:
    """|a table cell| (None where it is empty: the study has no such estimate)."""
    return abs(float(row[key])) if row.get(key) else None


def _rel(row: dict, base: dict, key: str) -> float:
    return abs(float(row[key]) - float(base[key])) / abs(float(base[key]))


def _domain(rows: list[dict]) -> list[dict]:
    """The domain study's rows against the default lengths' row of the same stage, where both flows settled on
    the default numerics: a flow that needed the fallback discretisation (``fluid_numerics`` "relaxed" or
    "upwind") differs by that discretisation, not by the pipe's length, and is left out."""
    def plain(r: dict) -> bool:
        return r.get("fluid_numerics", "default") in ("default", "")

    return [_budget_row(r["pH"], "domain length", f"{r['upstream_mm']} / {r['downstream_mm']} mm",
                        _rel(r, d, "radius_fsi_mm"), abs(float(r["far"]) - float(d["far"])),
                        abs(float(r["flow_rate_fsi_change"])),
                        float(r["wall_time_s"]), "change from the default 6.0 / 15.0 mm (coarse)")
            for r in rows if r["variant"] != "default" and plain(r)
            for d in rows if d["variant"] == "default" and d["stage"] == r["stage"] and plain(d)]


def _models(rows: list[dict]) -> list[dict]:
    out = []
    for r in rows:
        if not _at_valve_drive(r):
            continue
        cost = float(r["cpu_s"]) if r.get("cpu_s") else (float(r["wall_s"]) if r.get("wall_s") else None)
        kind = _wedge_kind(r["solver"])
        if kind is not None:
            errs = model_errors(kind[0], kind[1], path=None, rows=rows, pH=r["pH"], intensity=kind[2])
            if errs:
                out.append(_budget_row(r["pH"], "flow model", f"{choice_label(*kind)} ({r['level']})",
                                       errs["radius_fsi_mm"][0], errs["far"][0], errs["flow_rate_fsi_m3s"][0],
                                       cost, "against the 3D reference ref2, plus its own uncertainty"))
        elif r["level"] == "ref2":
            q = float(r["flow_rate_m3s"])
            out.append(_budget_row(r["pH"], "3D reference", "ref2", _number(r, "radius_fsi_mesh_error") /
                                   float(r["radius_fsi_mm"]), _number(r, "far_mesh_error"),
                                   (_number(r, "flow_rate_mesh_error") + _number(r, "flow_rate_stderr")) / abs(q),
                                   cost, "two-level mesh error and window standard error; window converged: "
                                   f"{r.get('window_converged') or 'not stated'}"))
    return out


def numerics_budget(level: str | None, path: Path = ACCURACY_CSV) -> dict[str, float]:
    """How far a change of numerics may move each output at mesh ``level``: a tenth (``NUMERICS_SHARE``) of the
    smallest mesh error the accuracy study measured at that level over its stages (relative; ``far``
    absolute). Empty for a level the study did not measure."""
    return {k: NUMERICS_SHARE * min(v) for k, v in mesh_errors(level, path).items()}


def richardson(values: list[float], h: list[float]) -> tuple[float | None, float | None]:
    """Extrapolated value and observed order from three solutions on meshes of size h (coarse to fine).

    Solves (f1 - f2) / (f2 - f3) = (h1^p - h2^p) / (h2^p - h3^p) for p by bisection (non-constant
    refinement ratio), then f_ext = f3 - (f2 - f3) h3^p / (h2^p - h3^p). None when the three are not
    monotone (no asymptotic range).
    """
    f1, f2, f3 = values
    h1, h2, h3 = h
    d12, d23 = f1 - f2, f2 - f3
    if d23 == 0 or d12 == 0 or d12 * d23 < 0:
        return None, None
    target = d12 / d23

    def g(p: float) -> float:
        return (h1**p - h2**p) / (h2**p - h3**p) - target

    lo, hi = 0.05, 8.0
    if g(lo) * g(hi) > 0:
        return None, None
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if g(lo) * g(mid) <= 0:
            hi = mid
        else:
            lo = mid
    p = 0.5 * (lo + hi)
    return f3 - d23 * h3**p / (h2**p - h3**p), p
