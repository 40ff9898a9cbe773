"""Every public class, function and method of the listed modules has a docstring; the contract's and the
stage factories' are numpydoc (a Parameters section where there are parameters), as python-control's.

To cover another module, add its name to DOCUMENTED (or NUMPYDOC for the stricter style).
"""
from __future__ import annotations

import importlib
import inspect

import pytest

#: Modules whose public classes, functions and methods need a docstring.
DOCUMENTED = [
    "maglev_msgs_py.contract",
    "maglev_msgs_py.node_tools",
    "maglev_control.stages",
    "maglev_control.params",
    "maglev_control.liftoff",
    "maglev_control.pairing",
    "maglev_control.stream",
    "maglev_control.messages",
    "maglev_plant_sim.stepper",
    "maglev_plant_sim.factory",
    "maglev_bringup.errors",
    "maglev_bringup.offline.table3",
    "maglev_bringup.results.runs",
    "maglev_bringup.results.tables",
    "maglev_bringup.graph.client",
    "maglev_bringup.graph.capacity",
    "maglev_bringup.offline.calibration",
    "maglev_bringup.cli",
    "maglev_bringup.cli.output",
    "maglev_bringup.cli.ros_experiment",
]
#: Modules whose public functions with parameters document them in a numpydoc Parameters section.
NUMPYDOC = ["maglev_msgs_py.contract", "maglev_control.stages", "maglev_control.params"]


def _public(module):
    """(qualified name, object) of the public classes and functions defined in `module`, and their methods."""
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isclass(obj):
            yield name, obj
            for meth_name, meth in vars(obj).items():
                if meth_name.startswith("_"):
                    continue
                func = meth.fget if isinstance(meth, property) else getattr(meth, "__func__", meth)
                if inspect.isfunction(func):
                    yield f"{name}.{meth_name}", func
        elif inspect.isfunction(obj):
            yield name, obj


@pytest.mark.parametrize("module_name", DOCUMENTED)
def test_every_public_name_has_a_docstring(module_name):
    module = importlib.import_module(module_name)
    assert (module.__doc__ or "").strip(), f"{module_name} has no module docstring"
    missing = [name for name, obj in _public(module) if not (inspect.getdoc(obj) or "").strip()]
    assert not missing, f"{module_name}: no docstring on {', '.join(missing)}"


@pytest.mark.parametrize("module_name", NUMPYDOC)
def test_numpydoc_functions_document_their_parameters(module_name):
    module = importlib.import_module(module_name)
    bad = []
    for name, obj in _public(module):
        if not inspect.isfunction(obj) or "." in name:
            continue
        params = [p for p in inspect.signature(obj).parameters.values() if p.name not in ("self", "cls")]
        doc = inspect.getdoc(obj) or ""
        if params and "Parameters\n----------" not in doc:
            bad.append(name)
        elif params:
            documented = doc.split("Parameters\n----------", 1)[1]
            bad += [f"{name}({p.name})" for p in params if p.name not in documented]
    assert not bad, f"{module_name}: no numpydoc Parameters section for {', '.join(bad)}"
