"""Every public class, function and method of the listed modules has a docstring; the contract's, the
stage factories' and the stage modules' are numpydoc (a Parameters section where there are parameters),
as python-control's.

Numba kernels (``@kernel`` from maglev_common.jit: dispatchers) count as functions of the module whose
``py_func`` they wrap, and are inspected through ``py_func``. Properties need a docstring only.

To cover another module, add its name to DOCUMENTED (or NUMPYDOC for the stricter style; NUMPYDOC_METHODS
applies it to the methods and constructors of its classes too).
"""
from __future__ import annotations

import functools
import importlib
import inspect

import pytest

#: The stage modules: their kernels, classes and methods follow numpydoc (NUMPYDOC_METHODS).
STAGE_MODULES = [
    "maglev_control.sensor",
    "maglev_control.estimation",
    "maglev_control.laws",
    "maglev_control.layout",
    "maglev_control.allocation",
    "maglev_control.lti",
    "maglev_control.filters",
    "maglev_control.observer",
    "maglev_control.trajectory",
    "maglev_common.model",
    "maglev_common.jit",
    "maglev_common.state",
    "maglev_control.algdiff",
    "maglev_control.recursive_fir",
    "maglev_plant_sim.plate",
    "maglev_plant_sim.faults",
    "maglev_plant_sim.truth",
    "maglev_plant_sim.driver",
    "maglev_bringup.offline.simulation",
]
#: Modules whose public classes, functions and methods need a docstring.
DOCUMENTED = [
    "maglev_msgs_py.contract",
    "maglev_msgs_py.node_tools",
    "maglev_msgs_py.decimate",
    "maglev_control.stages",
    "maglev_common.params",
    "maglev_control.liftoff",
    "maglev_control.pairing",
    "maglev_control.stream",
    "maglev_control.messages",
    "maglev_plant_sim.stepper",
    "maglev_plant_sim.factory",
    "maglev_bringup.errors",
    "maglev_bringup.config",
    "maglev_bringup.offline.table3",
    "maglev_bringup.results.runs",
    "maglev_bringup.results.completeness",
    "maglev_bringup.results.tables",
    "maglev_bringup.graph.client",
    "maglev_bringup.graph.capacity",
    "maglev_bringup.offline.calibration",
    "maglev_bringup.cli",
    "maglev_bringup.cli.output",
    "maglev_bringup.cli.overrides",
    "maglev_bringup.cli.ros_experiment",
    "maglev_bringup.cli.view",
    "maglev_bringup.view.channels",
    "maglev_bringup.view.params",
    "maglev_bringup.graph.view",
    "maglev_bringup.results.report",
    "maglev_bringup.cli.stability",
    "maglev_bringup.analysis.lti",
    "maglev_bringup.analysis.linearise",
    "maglev_bringup.analysis.stability",
    "maglev_bringup.analysis.predict",
    "maglev_bringup.analysis.tune",
    "maglev_bringup.analysis.figures",
    "maglev_bringup.cli.tune",
] + STAGE_MODULES
#: Modules whose public functions (kernels included) with parameters document them in a numpydoc
#: Parameters section, under a one-line summary.
NUMPYDOC = ["maglev_msgs_py.contract", "maglev_control.stages", "maglev_common.params", "maglev_bringup.view.channels",
            "maglev_bringup.view.params"] + STAGE_MODULES
#: NUMPYDOC modules where the rule also applies to the public methods of the classes and to the classes
#: themselves (their docstring documents the constructor's parameters); properties there have a one-line
#: docstring.
NUMPYDOC_METHODS = STAGE_MODULES


def _kernel_function(obj, module):
    """The Python function of a numba dispatcher defined in `module`, else None."""
    func = getattr(obj, "py_func", None)
    if inspect.isfunction(func) and func.__module__ == module.__name__:
        return func
    return None


def _public(module):
    """(qualified name, object) of the public classes, functions and kernels defined in `module`, and of the
    classes' public methods and properties (kernels as their ``py_func``, properties as the property)."""
    for name, obj in vars(module).items():
        if name.startswith("_"):
            continue
        func = _kernel_function(obj, module)
        if func is not None:
            yield name, func
            continue
        if getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isclass(obj):
            yield name, obj
            for meth_name, meth in vars(obj).items():
                if meth_name.startswith("_"):
                    continue
                if isinstance(meth, (property, functools.cached_property)):
                    yield f"{name}.{meth_name}", meth
                    continue
                func = getattr(meth, "__func__", meth)
                func = _kernel_function(func, module) or func
                if inspect.isfunction(func):
                    yield f"{name}.{meth_name}", func
        elif inspect.isfunction(obj):
            yield name, obj


def _parameters(obj):
    """The parameters of a function, or of a class's constructor, without self and cls ([] if unknown)."""
    try:
        signature = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    return [p for p in signature.parameters.values() if p.name not in ("self", "cls")]


def _own_constructor(cls) -> bool:
    """Whether `cls` (or a base class defined with it, e.g. a dataclass) defines its own __init__."""
    return any("__init__" in vars(base) for base in cls.__mro__ if base.__module__ == cls.__module__)


@pytest.mark.parametrize("module_name", DOCUMENTED)
def test_every_public_name_has_a_docstring(module_name):
    module = importlib.import_module(module_name)
    assert (module.__doc__ or "").strip(), f"{module_name} has no module docstring"
    missing = [name for name, obj in _public(module) if not (inspect.getdoc(obj) or "").strip()]
    assert not missing, f"{module_name}: no docstring on {', '.join(missing)}"


@pytest.mark.parametrize("module_name", NUMPYDOC)
def test_numpydoc_functions_document_their_parameters(module_name):
    module = importlib.import_module(module_name)
    methods = module_name in NUMPYDOC_METHODS
    bad = []
    for name, obj in _public(module):
        if isinstance(obj, (property, functools.cached_property)):
            if methods and "\n" in (inspect.getdoc(obj) or "").strip():
                bad.append(f"{name} (a property's docstring is one line)")
            continue
        if inspect.isclass(obj):
            if not methods or not _own_constructor(obj):
                continue
        elif not inspect.isfunction(obj) or ("." in name and not methods):
            continue
        doc = inspect.getdoc(obj) or ""
        summary = doc.split("\n\n", 1)[0]
        if "\n" in summary:
            bad.append(f"{name} (summary of more than one line)")
        params = _parameters(obj)
        if params and "Parameters\n----------" not in doc:
            bad.append(name)
        elif params:
            documented = doc.split("Parameters\n----------", 1)[1]
            bad += [f"{name}({p.name})" for p in params if p.name not in documented]
    assert not bad, (f"{module_name}: not numpydoc (name: no Parameters section, name(p): p undocumented, "
                     f"or as noted): {', '.join(bad)}")
