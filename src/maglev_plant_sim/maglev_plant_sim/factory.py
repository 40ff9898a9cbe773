"""Building the plate stage from a flat parameter dictionary (truth.* keys for TruthParameters)."""
from __future__ import annotations

from maglev_control.stages import sampling

from .plate import Plate
from .truth import TruthParameters


def make_plate(params: dict) -> Plate:
    fs, _ = sampling(params)
    truth = TruthParameters.from_dict({k[len("truth."):]: v for k, v in params.items() if k.startswith("truth.")})
    return Plate(truth, fs=fs, seed=int(params.get("seed", 0)), substeps=int(params.get("substeps", 1)))
