"""cosim's one compiled piece: the OpenFOAM function object of live runs (cosim.foam.live), built on this machine.

Debian's openfoam package ships OpenFOAM's libraries but not its headers or wmake. The headers come from
the package's own source (``apt-get source --download-only openfoam``: the exact v1912 tree the libraries
were built from), and g++ compiles ``native_src/cosimExchange.C`` against them with the flags of Debian's build
(double precision, 32-bit labels, C++11). ``scripts/install.sh`` does all of it; by hand::

    python -m cosim.foam.native [--source DIR]   # DIR: an unpacked OpenFOAM v1912 source tree

The library lands in ``$COSIM_NATIVE_DIR`` (default ``~/.local/share/cosim/native``), named by a hash of the
source and the OpenFOAM version, so a changed source is rebuilt and never loaded stale.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

from ..errors import SolverError
from .run import find_openfoam

__all__ = ["SOURCE", "library", "find_library", "build", "fetch_sources", "source_entries"]

SOURCE = Path(__file__).with_name("native_src") / "cosimExchange.C"
#: the parts of OpenFOAM's source tree the function object includes
_TREES = ("src/OpenFOAM", "src/OSspecific/POSIX", "src/finiteVolume", "src/meshTools")
_FLAGS = ["-std=c++11", "-m64", "-O2", "-fPIC", "-shared", "-DOPENFOAM=1912", "-DWM_DP", "-DWM_LABEL_SIZE=32",
          "-DNoRepository", "-ftemplate-depth-100"]
_LIBS = ["-lfiniteVolume", "-lmeshTools", "-lOpenFOAM"]


def _home() -> Path:
    return Path(os.environ.get("COSIM_NATIVE_DIR") or Path.home() / ".local" / "share" / "cosim" / "native")


def library() -> Path:
    """Where the library of this source and this OpenFOAM lives (built or not)."""
    foam = find_openfoam()
    key = hashlib.sha256(SOURCE.read_bytes() + foam.version.encode()).hexdigest()[:12]
    return _home() / f"libcosimExchange-{key}.so"


def find_library() -> Path | None:
    """The built library, or None."""
    try:
        path = library()
    except SolverError:
        return None
    return path if path.is_file() else None


def fetch_sources(dest: Path) -> Path:
    """The OpenFOAM source tree of the installed package, unpacked into ``dest`` (the parts the build needs).

    Needs a deb-src entry for Debian's main archive (scripts/install.sh adds one)."""
    dest.mkdir(parents=True, exist_ok=True)
    have = sorted(dest.glob("openfoam-OpenFOAM-v1912*"))
    if have and all((have[-1] / t).is_dir() for t in _TREES):
        return have[-1]
    with tempfile.TemporaryDirectory(dir=dest) as tmp:
        done = subprocess.run(["apt-get", "source", "--download-only", "openfoam"], cwd=tmp,
                              capture_output=True, text=True, timeout=900)
        archives = sorted(Path(tmp).glob("openfoam_*.orig.tar.*"))
        if done.returncode != 0 or not archives:
            raise SolverError("could not download OpenFOAM's source (apt-get source --download-only openfoam): "
                              + (done.stderr.strip().splitlines() or ["no archive"])[-1]
                              + "; add a deb-src entry for Debian's archive (scripts/install.sh does)")
        with tarfile.open(archives[-1]) as tar:
            members = [m for m in tar.getmembers()
                       if any(f"/{t}/" in m.name or m.name.endswith(f"/{t}") for t in (*_TREES, "wmake"))]
            tar.extractall(dest, members=members, filter="tar")
    have = sorted(dest.glob("openfoam-OpenFOAM-v1912*"))
    if not have:
        raise SolverError(f"the OpenFOAM source archive did not unpack into {dest}")
    return have[-1]


def source_entries(sources: str, lists: str = "") -> str:
    """The machine's own binary apt entries repeated as source entries (deb822 text).

    ``sources``: the text of the ``*.sources`` files (deb822 stanzas); ``lists``: of the one-line ``*.list``
    files. Each stanza or line of type ``deb`` comes back as ``deb-src`` with the same URIs, suites and
    components, so the source package comes from whatever mirror the machine is set up with."""
    out = []
    for stanza in sources.split("\n\n"):
        fields = [ln for ln in stanza.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        types = next((ln.split(":", 1)[1].split() for ln in fields if ln.lower().startswith("types:")), [])
        if "deb" not in types or any(ln.lower().startswith("enabled:") and "no" in ln.lower() for ln in fields):
            continue
        out.append("\n".join("Types: deb-src" if ln.lower().startswith("types:") else ln for ln in fields))
    for line in lists.splitlines():
        m = re.match(r"deb\s+(?:\[([^]]*)\]\s+)?(\S+)\s+(\S+)\s*(.*)$", line.split("#", 1)[0].strip())
        if m is None:
            continue
        opts, uri, suite, components = m.group(1) or "", m.group(2), m.group(3), m.group(4).split()
        signed = [o.split("=", 1)[1] for o in opts.split() if o.startswith("signed-by=")]
        stanza = ["Types: deb-src", f"URIs: {uri}", f"Suites: {suite}"]
        if components:
            stanza.append(f"Components: {' '.join(components)}")
        if signed:
            stanza.append(f"Signed-By: {signed[0]}")
        out.append("\n".join(stanza))
    return "\n\n".join(out) + ("\n" if out else "")


def _machine_source_entries(root: Path = Path("/etc/apt")) -> str:
    sources = "\n\n".join(p.read_text() for p in sorted((root / "sources.list.d").glob("*.sources")))
    lists = "\n".join(p.read_text() for p in [root / "sources.list", *sorted((root / "sources.list.d").glob("*.list"))]
                      if p.is_file())
    return source_entries(sources, lists)


def build(source_tree: Path | None = None, *, quiet: bool = False) -> Path:
    """Compile the exchange function object (if this source and OpenFOAM have no library yet); its path."""
    target = library()
    if target.is_file():
        return target
    if shutil.which("g++") is None:
        raise SolverError("building cosim's function object needs g++ (apt-get install g++)")
    tree = Path(source_tree) if source_tree is not None else fetch_sources(_home() / "openfoam-src")
    env = {**os.environ, "WM_PROJECT_DIR": str(tree), "WM_DIR": str(tree / "wmake")}
    includes = []
    for t in _TREES:
        if not (tree / t / "lnInclude").is_dir():
            subprocess.run(["bash", str(tree / "wmake" / "wmakeLnInclude"), "-u", str(tree / t)], env=env,
                           check=True, capture_output=True, timeout=600)
        includes.append(f"-I{tree / t / 'lnInclude'}")
    link = ["-L/usr/lib"]  # Debian's libOpenFOAM.so, libfiniteVolume.so, libmeshTools.so
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(".tmp.so")
    cmd = ["g++", *_FLAGS, *includes, str(SOURCE), "-o", str(tmp), *link, *_LIBS]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise SolverError(f"compiling {SOURCE.name} failed: {done.stderr.strip()[-2000:]}")
    os.replace(tmp, target)
    if not quiet:
        print(f"built {target}")
    return target


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cosim.foam.native", description=__doc__.splitlines()[0])
    ap.add_argument("--source", type=Path, help="an unpacked OpenFOAM v1912 source tree (default: download it)")
    ap.add_argument("--apt-source-entries", action="store_true",
                    help="print this machine's apt entries as deb-src entries (deb822) and exit")
    args = ap.parse_args(argv)
    if args.apt_source_entries:
        print(_machine_source_entries(), end="")
        return 0
    try:
        build(args.source)
    except (SolverError, subprocess.SubprocessError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
