"""maglev_common: the tools the simulated plate and the controllers share, at the bottom of the house.

``jit`` (how the per-sample kernels are compiled and cached), ``params`` (the sampling f_s and M of a
parameters dictionary, the stages' configuration dataclasses from it), ``model`` (the plate and magnet
model of Table 2 and eqs. (1), (2), (4), (11) that the controllers design with and the truth perturbs),
``state`` (the record a stage's state is saved as, its flat vector).

It sits below ``maglev_control`` and ``maglev_plant_sim``, which are siblings above it, so neither the
plant nor the controllers depend on the other's package for what they both need.

May import: numpy, numba, maglev_msgs_py.contract (the graph-wide values, plain data); nothing else of the
maglev packages (it names none of the packages above it).
"""
