"""Every exception class of cosim and solid crosses a process boundary intact (a sweep's worker pool, Dask).

The classes are discovered by walking both packages, so a new error class is covered without editing this
file: each is built from sample arguments chosen by its ``__init__``'s annotations, pickled and unpickled,
and must come back as the same type with the same message, args and attributes.
"""

from __future__ import annotations

import importlib
import inspect
import pickle
import pkgutil
from pathlib import Path

import pytest

import cosim
import solid
from solid import LimitPoint, SolveInfo

SAMPLES = {
    "str": "sample text", "str | None": "sample.log", "Path": Path("/sample/stage-01-pH4.15/solid_state.npz"),
    "float": 1.25, "int": 7, "int | None": -9, "dict | None": {"pH": 5.0, "target_pH": 5.6},
    "SolveInfo": SolveInfo(converged=False, pH=5.0, newton_iterations=3, continuation_steps=2, residual=1e-3,
                           limit_points=(LimitPoint(kind="maximum", path_index=4, load_factor=0.4, pH=5.0,
                                                    peak_displacement_m=1e-5, in_contact=False,
                                                    eigenvalues=(1e-3, -2e-3), det_signs=(1, -1),
                                                    bracket=(0.39, 0.41)),)),
}


def _error_classes() -> list[type[BaseException]]:
    found = {}
    for package in (cosim, solid):
        names = [package.__name__] + [m.name for m in pkgutil.walk_packages(package.__path__, package.__name__ + ".")
                                      if not m.name.endswith("__main__")]
        for name in names:
            module = importlib.import_module(name)
            for _, obj in inspect.getmembers(module, inspect.isclass):
                if issubclass(obj, BaseException) and obj.__module__ == name:
                    found[f"{name}.{obj.__qualname__}"] = obj
    return [found[k] for k in sorted(found)]


CLASSES = _error_classes()


def _sample(cls: type[BaseException]) -> BaseException:
    try:
        params = inspect.signature(cls).parameters
    except ValueError:  # no __init__ of its own: the builtin exception's (any positional arguments)
        return cls("sample message")
    kwargs = {}
    for name, param in params.items():
        if param.kind in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
            continue
        annotation = param.annotation
        annotation = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
        if annotation not in SAMPLES:
            pytest.fail(f"no sample value for {cls.__qualname__}({name}: {annotation}): add one to SAMPLES")
        kwargs[name] = SAMPLES[annotation]
    return cls(**kwargs)


def test_the_known_error_classes_are_discovered():
    names = {c.__name__ for c in CLASSES}
    assert {"SceneError", "StateFileError", "OutputWriteError", "SolverError", "ConvergenceError", "MeshError",
            "FoamNotFoundError", "GelConvergenceError", "GelNoEquilibriumError", "KineticsConvergenceError"} <= names


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: f"{c.__module__}.{c.__qualname__}")
def test_every_error_class_survives_a_pickle_round_trip(cls):
    original = _sample(cls)
    for protocol in range(pickle.HIGHEST_PROTOCOL + 1):
        again = pickle.loads(pickle.dumps(original, protocol=protocol))
        assert type(again) is cls
        assert str(again) == str(original) and again.args == original.args
        assert repr(vars(again)) == repr(vars(original))
