"""Reading a finished case: function-object columns (numpy), raw gel-surface files and patch geometry.

No OpenFOAM field file is parsed by hand: per-iteration integrals come from the function objects'
plain ``.dat`` columns, per-face gel values from their ``.raw`` surface output (full precision), face
centres, areas and normals in float64 from the polyMesh the fields belong to (``polymesh.py``), and
the inlet and outlet p and U from pyvista's OpenFOAM reader (float32 values).
"""

from __future__ import annotations

import math
import re
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from solid.mesh import surface_angle

from ..errors import SolverError
from ..hydraulics import full_pipe_factor
from .polymesh import patch_geometry

__all__ = [
    "log_progress",
    "execution_time",
    "GelSurface",
    "read_columns",
    "read_raw",
    "read_solver_info",
    "read_gel_surface",
    "read_patch_fluxes",
    "Monitors",
]


_TIME = re.compile(r"^Time = (\S+)$", re.M)
_RESIDUAL = re.compile(r"Solving for (\w+), Initial residual = ([-+0-9.eE]+)")


def log_progress(log: str | Path, tail_bytes: int = 16384) -> tuple[int, dict[str, float]]:
    """The last SIMPLE iteration in a running simpleFoam log and the first initial residual of each field in
    it (read from the log's tail only: cheap enough to call every second)."""
    with open(log, "rb") as fh:
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(max(0, size - tail_bytes))
        text = fh.read().decode("utf-8", errors="replace")
    times = list(_TIME.finditer(text))
    if not times:
        return 0, {}
    last = times[-1]
    residuals: dict[str, float] = {}
    for m in _RESIDUAL.finditer(text, last.end()):
        residuals.setdefault(m.group(1), float(m.group(2)))
    try:
        iteration = int(float(last.group(1)))
    except ValueError:
        iteration = 0
    return iteration, residuals


_EXECUTION = re.compile(r"^ExecutionTime = ([-+0-9.eE]+) s", re.M)


def execution_time(log: str | Path, tail_bytes: int = 16384) -> float:
    """simpleFoam's own last ``ExecutionTime`` (s, CPU time of the solver process) in a finished log; 0 if none."""
    with open(log, "rb") as fh:
        fh.seek(0, 2)
        fh.seek(max(0, fh.tell() - tail_bytes))
        text = fh.read().decode("utf-8", errors="replace")
    found = _EXECUTION.findall(text)
    return float(found[-1]) if found else 0.0


#: Lines of the function objects' files already parsed, by path: (the bytes of those whole lines, their rows).
#: A held run's judge reads the monitors at every hold; parsing each file whole again made the reads grow with
#: the run (29 ms per read of the 8 files at 470 iterations, 2-3 s of a 750-iteration coarse solve, during
#: which simpleFoam waits). A file's parsed lines are reused only while the file still begins with exactly
#: those bytes, so the rows are those of a parse of the whole file.
_PARSED: OrderedDict[tuple[str, Path], tuple[bytes, list]] = OrderedDict()
_PARSED_FILES = 64


def _rows(path: Path, kind: str, parse) -> list:
    """The rows of ``path``, ``parse`` applied to each of its lines (None: no row), with the whole lines
    parsed by an earlier call reused when the file has only grown since. OSError when it cannot be read."""
    raw = path.read_bytes()
    key = (kind, path)
    done, rows = _PARSED.pop(key, (b"", []))
    if not raw.startswith(done):
        done, rows = b"", []
    end = raw.rfind(b"\n") + 1
    if end > len(done):
        rows = rows + [r for line in raw[len(done):end].decode("utf-8", errors="replace").splitlines()
                       if (r := parse(line)) is not None]
        done = raw[:end]
    _PARSED[key] = (done, rows)
    while len(_PARSED) > _PARSED_FILES:
        _PARSED.popitem(last=False)
    tail = [r for line in raw[end:].decode("utf-8", errors="replace").splitlines() if (r := parse(line)) is not None]
    return rows + tail


def _value(token: str) -> float | str:
    try:
        return float(token)
    except ValueError:
        return token


def _column_row(line: str) -> tuple[float | str, ...] | None:
    r = line.replace("(", " ").replace(")", " ").split()
    return tuple(map(_value, r)) if r and not r[0].startswith("#") else None


def _info_row(line: str) -> tuple[float | str, ...] | None:
    r = line.split()
    if not r:
        return None
    return tuple(r) if r[0].startswith("#") else tuple(map(_value, r))


def read_columns(path: str | Path) -> np.ndarray:
    """A function object's ``.dat`` file as a float array (vector parentheses dropped, ``#`` comments skipped)."""
    path = Path(path)
    try:
        rows = _rows(path, "columns", _column_row)
    except OSError as exc:
        raise SolverError(f"missing function-object output {path}: {exc}") from None
    if not rows:
        return np.empty((0, 0))
    width = min(len(r) for r in rows)
    return np.array([r[:width] for r in rows], dtype=float)


def read_solver_info(path: str | Path) -> dict[str, np.ndarray]:
    """The solverInfo columns by name (``Time``, ``p_initial``, ``Ux_initial``, ...), numeric ones only."""
    path = Path(path)
    lines = _rows(path, "solverInfo", _info_row)
    header = next((ln for ln in lines if ln[:2] == ("#", "Time")), None)
    if header is None:
        raise SolverError(f"no header line in {path}")
    names = header[1:]
    data = [ln for ln in lines if not (isinstance(ln[0], str) and ln[0].startswith("#"))]
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(names):
        try:
            out[name] = np.array([row[j] for row in data], dtype=float)
        except (ValueError, IndexError):
            continue
    return out


@dataclass
class Monitors:
    """Per-iteration histories (wedge values, SI; kinematic pressure scaled by density already)."""

    iteration: np.ndarray
    flow_rate: np.ndarray  # outlet volume flow rate on the wedge, m^3/s
    flow_rate_in: np.ndarray  # inlet (negative: inflow), m^3/s
    gel_force: np.ndarray  # (n, 3) pressure+viscous force on the gel, N (wedge)
    gel_pressure_force: np.ndarray  # (m, 3) at the run's write times (every iteration in older cases)
    gel_viscous_force: np.ndarray  # (m, 3)
    pipe_force: np.ndarray  # (m, 3) on the pipe wall at the run's write times (its last iteration), N (wedge)
    inlet_p_area: np.ndarray  # integral of p dA over the inlet (a plane x = const), m^4/s^2 (kinematic)
    outlet_p_area: np.ndarray
    u_max: np.ndarray  # max |U| in the domain, m/s
    residuals: dict[str, np.ndarray]

    @classmethod
    def read(cls, case: str | Path, *, density: float | None = None) -> Monitors:
        """The monitors of the case's last run. The gel force of every iteration is the dragGel
        coefficients times rho / 2 (``density``, kg/m^3) when forcesGel wrote fewer rows (the template's
        forcesGel and forcesPipe run at write times only); their rows are the pressure / viscous split
        and the pipe force at those times. With ``density`` given, a run still going (no write time
        yet, so no forcesGel or forcesPipe file) reads with an empty split and pipe force."""
        pp = Path(case) / "postProcessing"

        def dat(name: str, file: str = "surfaceFieldValue.dat") -> np.ndarray:
            return read_columns(pp / name / "0" / file)

        def at_write_times(name: str) -> np.ndarray:
            path = pp / name / "0" / "force.dat"
            return np.empty((0, 0)) if density is not None and not path.exists() else read_columns(path)

        q = dat("flowOutlet")
        qin = dat("flowInlet")
        fg = at_write_times("forcesGel")
        fp = at_write_times("forcesPipe")
        pin = dat("pressureInlet")
        pout = dat("pressureOutlet")
        um = dat("UMax", "fieldMinMax.dat")
        res = read_solver_info(pp / "residuals" / "0" / "solverInfo.dat")
        n = min(len(a) for a in (q, qin, pin, pout, um))
        if len(fg) >= n > 0:  # forcesGel every iteration (older cases)
            gel = fg[:n, 1:4]
        else:
            if density is None:
                raise SolverError(f"forcesGel in {pp} has {len(fg)} of {n} rows and no density was given "
                                  "to read the gel force from the dragGel coefficients")
            c = dat("dragGel", "coefficient.dat")
            n = min(n, len(c))
            # dragDir x, liftDir y, sideDir -z; pDyn Aref = rho / 2 (magUInf = Aref = 1)
            gel = np.column_stack([c[:n, 1], c[:n, 3], -c[:n, 2]]) * (0.5 * density)
        if n == 0:
            raise SolverError(f"no iterations recorded in {pp}")
        split = fg[:n] if len(fg) >= n else fg
        return cls(
            iteration=q[:n, 0],
            flow_rate=q[:n, 1],
            flow_rate_in=qin[:n, 1],
            gel_force=gel,
            gel_pressure_force=split[:, 4:7] if split.size else np.empty((0, 3)),
            gel_viscous_force=split[:, 7:10] if split.size else np.empty((0, 3)),
            pipe_force=fp[:, 1:4] if fp.size else np.empty((0, 3)),
            inlet_p_area=pin[:n, 1],
            outlet_p_area=pout[:n, 1],
            u_max=um[:n, 2],
            residuals={k: v[:n] for k, v in res.items()},
        )

    def since(self, iteration: int) -> Monitors:
        """The per-iteration histories after ``iteration`` (a live run's current solve, cosim.foam.live); the
        write-time rows (the force split, the pipe force) are kept whole: their last row is the last write."""
        return self._keep(self.iteration > iteration)

    def until(self, iteration: int) -> Monitors:
        """The per-iteration histories up to ``iteration`` (a held run judged at a hold); write-time rows whole."""
        return self._keep(self.iteration <= iteration)

    def _keep(self, keep: np.ndarray) -> Monitors:
        return replace(
            self, iteration=self.iteration[keep], flow_rate=self.flow_rate[keep],
            flow_rate_in=self.flow_rate_in[keep], gel_force=self.gel_force[keep],
            inlet_p_area=self.inlet_p_area[keep], outlet_p_area=self.outlet_p_area[keep],
            u_max=self.u_max[keep], residuals={k: v[keep] for k, v in self.residuals.items()})


@dataclass
class GelSurface:
    """Fluid load on the gel per patch face, sorted by increasing surface angle theta.

    x, r: face centres (m, r corrected from the wedge chord to the axisymmetric radius); theta: the gel's
    surface angle (rad, in [0, pi], solid.mesh.surface_angle): the polar angle about the origin from +x for
    the sphere, about the bonded corners' midpoint on the wall (facing the axis) for a lining; pressure_pa: static
    gauge pressure (Pa); shear_pa: tangential traction of the fluid on the gel (Pa), positive from the upstream
    end of the outline towards the downstream end; area_m2: face areas of the full 360-degree surface; normal:
    (n, 2) unit normal (x, r) out of the gel into the fluid; facing: the surface angle's orientation (+1 sphere,
    -1 lining), which turns the normal into that tangent, facing (n_r, -n_x).
    """

    x: np.ndarray
    r: np.ndarray
    theta: np.ndarray
    pressure_pa: np.ndarray
    shear_pa: np.ndarray
    area_m2: np.ndarray
    normal: np.ndarray
    facing: float = 1.0

    @property
    def tangent(self) -> np.ndarray:
        """(n, 2) unit tangent (x, r), the direction of positive shear: from the outline's upstream end onwards."""
        return self.facing * np.column_stack([self.normal[:, 1], -self.normal[:, 0]])

    @property
    def n_faces(self) -> int:
        return len(self.x)

    def axial_force(self) -> tuple[float, float]:
        """(pressure, shear) parts of the axial force on the gel (N, 360 deg) from these face values."""
        tx = self.facing * self.normal[:, 1]
        fp = float(np.sum(-self.pressure_pa * self.normal[:, 0] * self.area_m2))
        fs = float(np.sum(self.shear_pa * tx * self.area_m2))
        return fp, fs

    @classmethod
    def empty(cls) -> GelSurface:
        z = np.empty(0)
        return cls(z, z, z, z, z, z, np.empty((0, 2)))


def read_raw(path: Path) -> np.ndarray:
    """The numbers of an OpenFOAM surface-sampling .raw file (comment lines skipped), one row per face."""
    rows = [ln.split() for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    return np.array(rows, dtype=float).reshape(len(rows), -1)


def _patch_fields(case: Path, time: float, patches: list[str]) -> dict[str, dict[str, np.ndarray | None]]:
    """Boundary values of p and U on some patches at ``time`` (pyvista's reader, patch face order)."""
    import pyvista as pv

    foam = case / "case.foam"
    foam.touch()
    reader = pv.OpenFOAMReader(str(foam))
    reader.cell_to_point_creation = False
    times = reader.time_values
    if times:
        reader.set_active_time_value(min(times, key=lambda t: abs(t - time)))
    reader.disable_all_patch_arrays()
    for name in patches:
        reader.enable_patch_array(f"patch/{name}")
    boundary = reader.read()["boundary"]
    out = {}
    for name in patches:
        data = boundary[name].cell_data
        out[name] = {key: np.asarray(data[key], dtype=float) if key in data else None for key in ("p", "U")}
    return out


def read_gel_surface(case: str | Path, *, time: float, density: float, wedge_angle_deg: float,
                     pole: tuple[float, float] = (0.0, 0.0), facing: float = 1.0) -> GelSurface:
    """Per-face pressure and wall shear on the gel patch at ``time`` (full-precision raw output), sorted by the
    surface angle about ``pole`` (x, r in m) with orientation ``facing`` (the layout's: cosim.foam.mesh.BlockLayout)."""
    case = Path(case)
    folder = case / "postProcessing" / "gelSurface" / "surface"
    cands = sorted(folder.glob("*"), key=lambda p: abs(float(p.name) - time)) if folder.is_dir() else []
    if not cands:
        raise SolverError(f"no gel surface output under {folder}")
    # the moving averages (pMean, wallShearStressMean) when the run wrote them, else the last iterate
    pfile, wfile = cands[0] / "pMean_patch_gel.raw", cands[0] / "wallShearStressMean_patch_gel.raw"
    if not (pfile.is_file() and wfile.is_file()):
        pfile, wfile = cands[0] / "p_patch_gel.raw", cands[0] / "wallShearStress_patch_gel.raw"
    praw = read_raw(pfile)
    wraw = read_raw(wfile)
    if len(praw) == 0:
        return GelSurface.empty()
    geo = patch_geometry(case, "gel", float(cands[0].name))
    if len(geo.centre) != len(praw):
        raise SolverError(f"gel patch has {len(geo.centre)} faces but {len(praw)} raw values in {cands[0]}")
    # match the raw rows to the patch faces by centre (both OpenFOAM's own Cf, equal to round-off)
    c_raw = praw[:, :3]
    d = np.linalg.norm(geo.centre[:, None, :] - c_raw[None, :, :], axis=2)
    order = np.argmin(d, axis=0)
    miss = float(d[order, np.arange(len(order))].max())
    scale_m = float(np.abs(c_raw).max())
    if miss > 1e-6 * scale_m or len(np.unique(order)) != len(order):
        raise SolverError(f"gel raw output in {cands[0]} does not match the polyMesh it belongs to "
                          f"(largest centre distance {miss:.3g} m)")
    half = math.radians(wedge_angle_deg) / 2
    area360 = geo.area[order] * (math.pi / half) * (half / math.sin(half))
    n_gel = -geo.normal[order][:, :2]  # the area vectors point out of the fluid, into the gel
    n_gel /= np.linalg.norm(n_gel, axis=1, keepdims=True)
    x = c_raw[:, 0]
    # the flat wedge face's centroid sits at the chord: r_true ~ y / cos(half)
    r = c_raw[:, 1] / math.cos(half)
    # sign check: for a gel star-shaped about its pole (the sphere's centre, a lining's bonded corners' midpoint)
    # the outward normal points away from the pole
    if np.sum(n_gel[:, 0] * (x - pole[0]) + n_gel[:, 1] * (r - pole[1])) < 0:
        n_gel = -n_gel
    # the outline's upstream end -> its downstream end (the sphere's poles; a lining's W1 -> bore -> W2)
    tangent = facing * np.column_stack([n_gel[:, 1], -n_gel[:, 0]])
    wss = wraw[:, 3:5]  # OpenFOAM's wallShearStress: stress of the wall on the fluid (kinematic)
    shear = -density * np.sum(wss * tangent, axis=1)
    theta = surface_angle(x, r, pole=pole, facing=facing)
    idx = np.argsort(theta)
    return GelSurface(
        x=x[idx],
        r=r[idx],
        theta=theta[idx],
        pressure_pa=density * praw[idx, 3],
        shear_pa=shear[idx],
        area_m2=area360[idx],
        normal=n_gel[idx],
        facing=float(facing),
    )


def read_patch_fluxes(case: str | Path, *, time: float, density: float, wedge_angle_deg: float) -> dict:
    """Axial pressure force and momentum flux through inlet and outlet (N, 360 deg; float32 fields).

    Returns ``{patch: {"pressure_n": int p n_x dA, "momentum_n": int rho U_x (U.n) dA}}`` with n out of
    the fluid, for the axial momentum balance.
    """
    case = Path(case)
    fields = _patch_fields(case, time, ["inlet", "outlet"])
    scale = full_pipe_factor(wedge_angle_deg)
    out = {}
    for name, f in fields.items():
        geo = patch_geometry(case, name, time)
        if f["p"] is None or f["U"] is None or len(f["p"]) != len(geo.centre):
            raise SolverError(f"{case}: no p and U on patch '{name}' at time {time:g} matching its "
                              f"{len(geo.centre)} faces")
        n, a = geo.normal, geo.area
        p = density * f["p"]
        u = f["U"]
        un = np.sum(u * n, axis=1)
        out[name] = {
            "pressure_n": float(scale * np.sum(p * n[:, 0] * a)),
            "momentum_n": float(scale * density * np.sum(u[:, 0] * un * a)),
        }
    return out
