"""Building the plate stage from a flat parameter dictionary (truth.* keys for TruthParameters)."""
from __future__ import annotations

from maglev_common.params import sampling

from .plate import Plate
from .truth import TruthParameters


def truth_parameters(params: dict) -> TruthParameters:
    """The truth of the ``truth.<name>`` keys of `params` (defaults for the others); ValueError names a bad one."""
    return TruthParameters.from_dict({k[len("truth."):]: v for k, v in params.items() if k.startswith("truth.")})


def make_plate(params: dict) -> Plate:
    """The plate stage of `params`: fs (Hz), seed, substeps and the truth.* parameters."""
    fs, _ = sampling(params)
    return Plate(truth_parameters(params), fs=fs, seed=int(params.get("seed", 0)),
                 substeps=int(params.get("substeps", 1)))
