"""Building the four control-side stages from flat parameter dictionaries.

The ROS nodes and the in-process simulator both call these with the
parameters of the same file, so they build identical stages.
"""
from __future__ import annotations

from .allocation import Allocator, AllocatorConfig
from .estimation import EstimatorConfig, EstimatorStage
from .laws import MAX_AGE, ControllerStage, Gains
from .model import ControllerModel
from .params import config_from_params
from .sensor import SensorConditioning, SensorConfig


NS_PER_S = 1_000_000_000


def sample_ns(n: int, fs: float) -> int:
    """Exact time of sample n at f_s in ns (31250 ns per sample at 32 kHz); stamps of the graph."""
    return int(round(n * NS_PER_S / fs))


def sample_time(n: int, fs: float) -> float:
    """Time of sample n in s, as the graph's stamps carry it (sample_ns * 1e-9)."""
    return sample_ns(n, fs) * 1e-9


def sampling(params: dict) -> tuple[float, int]:
    """(f_s in Hz, block size M) from the common parameters."""
    fs = float(params.get("fs", 32000.0))
    M = int(params.get("block_size", 32))
    if not fs > 0 or M < 1:
        raise ValueError(f"need fs > 0 and block_size >= 1, got fs={fs}, block_size={M}")
    return fs, M


def make_sensor(params: dict) -> SensorConditioning:
    fs, _ = sampling(params)
    return SensorConditioning(config_from_params(SensorConfig, params), fs=fs)


def make_estimator(params: dict) -> EstimatorStage:
    fs, _ = sampling(params)
    return EstimatorStage(config_from_params(EstimatorConfig, params), fs=fs)


def make_controller(params: dict) -> ControllerStage:
    return ControllerStage(config_from_params(Gains, params), law=params.get("law", "mbc"),
                           reference_delay=bool(params.get("reference_delay", False)),
                           fallback=params.get("fallback", "mbc"), max_age=float(params.get("max_age", MAX_AGE)))


def make_allocator(params: dict) -> Allocator:
    return Allocator(ControllerModel(), config_from_params(AllocatorConfig, params))
