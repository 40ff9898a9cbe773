"""Building the four control-side stages from flat parameter dictionaries.

The ROS nodes and the in-process simulator both call these with the
parameters of the same file, so they build identical stages.
"""
from __future__ import annotations

import math

from maglev_msgs_py.contract import NS_PER_S, sample_ns

from maglev_common.model import ControllerModel
from maglev_common.params import config_from_params, sampling

from .allocation import Allocator, AllocatorConfig
from .estimation import EstimatorConfig, EstimatorStage
from .laws import MAX_AGE, ControllerStage, Gains
from .liftoff import KEEP_UP_GRACE_S, KEEP_UP_WINDOW_S, LATE_PERIODS, KeepUp, LiftOff, Regain
from .observer import observer_gain
from .sensor import SensorConditioning, SensorConfig

__all__ = ["NS_PER_S", "sample_ns", "sample_time", "sampling", "estimator_params", "check_estimator",
           "make_sensor", "make_estimator", "make_controller", "keep_up", "regain", "predict_horizon",
           "command_samples", "make_allocator"]


def sample_time(n: int, fs: float) -> float:
    """The time of sample n as the graph's stamps carry it.

    Parameters
    ----------
    n : int
        Sample index since sample 0.
    fs : float
        Sample rate f_s, Hz.

    Returns
    -------
    float
        ``sample_ns(n, fs) * 1e-9``, s (the stamp rounded to whole ns, as in the graph).
    """
    return sample_ns(n, fs) * 1e-9


def estimator_params(params: dict) -> dict:
    """The estimator's parameters as its stage takes them.

    Parameters
    ----------
    params : dict
        The estimator node's parameters: ``theta_auto`` (default true) selects the toolbox
        default theta, else ``theta`` is used; ``observer_poles`` is a list, 1/s.

    Returns
    -------
    dict
        A copy with ``theta`` NaN when theta_auto (EstimatorConfig's "toolbox default") and
        ``observer_poles`` a tuple.
    """
    q = dict(params)
    q["theta"] = math.nan if q.get("theta_auto", True) else float(q.get("theta", math.nan))
    if "observer_poles" in q:
        q["observer_poles"] = tuple(q["observer_poles"])
    return q


def check_estimator(params: dict) -> None:
    """Check that an estimator can be built from `params`, building nothing that lasts.

    Parameters
    ----------
    params : dict
        The estimator node's parameters (see :func:`estimator_params`).

    Raises
    ------
    ValueError
        With the reason: a differentiator that cannot be designed (Appendix A) or observer
        poles that are not three stable eigenvalues of (10).
    """
    fs, _ = sampling(params)
    config = config_from_params(EstimatorConfig, estimator_params(params))
    config.differentiator(fs)
    observer_gain(config.observer_poles)


def make_sensor(params: dict) -> SensorConditioning:
    """The sensor conditioning stage: checks, the notch (Sec. 4.2), the plane maps (3), (4).

    Parameters
    ----------
    params : dict
        The sensor node's parameters (``fs``, Hz; the fields of SensorConfig).

    Returns
    -------
    SensorConditioning
    """
    fs, _ = sampling(params)
    return SensorConditioning(config_from_params(SensorConfig, params), fs=fs)


def make_estimator(params: dict) -> EstimatorStage:
    """The estimation stage: the algebraic differentiators of Sec. 3.3 and the observer (10).

    Parameters
    ----------
    params : dict
        The estimator node's parameters (``fs``, Hz; see :func:`estimator_params`).

    Returns
    -------
    EstimatorStage
    """
    fs, _ = sampling(params)
    return EstimatorStage(config_from_params(EstimatorConfig, estimator_params(params)), fs=fs)


def make_controller(params: dict) -> ControllerStage:
    """The controller-selection stage, its reference the default lift-off.

    Parameters
    ----------
    params : dict
        The controller node's parameters: ``law``, ``fallback``, ``max_age`` (s),
        ``reference_delay``, ``predict_horizon`` (s, :func:`predict_horizon`), ``predict_model`` (predict with each
        law's own model and the command already sent: laws.input_of), ``per_sample`` (:func:`command_samples`),
        the gains of (7)-(21),
        ``hover_gap`` (m), ``liftoff_time`` (s) of the lift-off (:class:`~maglev_control.liftoff.LiftOff`),
        ``late_periods``, ``landing_time`` (s) of the gentle landing (:func:`keep_up`) and ``regain_error`` (m),
        ``regain_drop_time`` (s), ``regain_give_up`` of the taking back after a stretch without control
        (:func:`regain`).

    Returns
    -------
    ControllerStage
    """
    stage = ControllerStage(config_from_params(Gains, params), law=params.get("law", "mbc"),
                            reference_delay=bool(params.get("reference_delay", False)),
                            fallback=params.get("fallback", "mbc"), max_age=float(params.get("max_age", MAX_AGE)),
                            keep_up=keep_up(params), regain=regain(params),
                            predict_horizon=predict_horizon(params),
                            predict_model=bool(params.get("predict_model", False)),
                            samples=command_samples(params), fs=sampling(params)[0])
    stage.set_reference(LiftOff.from_params(params).reference())
    return stage


def predict_horizon(params: dict) -> float:
    """The laws' prediction horizon tau of a controller's parameters (laws.ControllerStage, predict_horizon).

    Parameters
    ----------
    params : dict
        The controller node's parameters: ``predict_horizon`` (s, default 0: the paper's laws).

    Returns
    -------
    float
        tau, s. A time, not a number of control periods: the same tau serves every block size M (maglev.yaml's
        2 ms holds Table 3 from M = 1 to 32; docs/results.md, "Control that accounts for its delays").
    """
    return float(params.get("predict_horizon", 0.0))


def command_samples(params: dict) -> int:
    """Inputs per command of a controller's parameters (laws.ControllerStage, samples).

    Parameters
    ----------
    params : dict
        The controller node's parameters: ``per_sample`` (default false) and ``block_size``.

    Returns
    -------
    int
        M with ``per_sample`` (one input per sample of the coming block, option 2b of issue 22), else 1 (one input
        held over the block, the paper's command at M = 1).
    """
    return sampling(params)[1] if params.get("per_sample", False) else 1


def regain(params: dict) -> Regain:
    """The controller's taking back of the plate after a stretch without control (:class:`~.liftoff.Regain`).

    Parameters
    ----------
    params : dict
        The controller node's parameters: ``regain_error`` (m, 0: off; default 1 mm), ``regain_drop_time``
        (s, default 0.5), ``regain_give_up`` (drops within liftoff.REGAIN_WINDOW_S, 0: never; default 3) and
        the lift-off's ``hover_gap`` (m) and ``liftoff_time`` (s).

    Returns
    -------
    Regain
    """
    d = Regain()
    return Regain(error=float(params.get("regain_error", d.error)),
                  drop_time=float(params.get("regain_drop_time", d.drop_time)), liftoff=LiftOff.from_params(params),
                  give_up=int(params.get("regain_give_up", d.give_up)))


def keep_up(params: dict) -> KeepUp:
    """The controller's watch on late estimates and its gentle landing (:class:`~maglev_control.liftoff.KeepUp`).

    Parameters
    ----------
    params : dict
        The controller node's parameters: ``late_periods`` (control periods M/f_s, 0: off; default
        liftoff.LATE_PERIODS, one period: the late age is ``late_periods * block_size / fs``, s) and
        ``landing_time`` (s, default 1.0); the window is liftoff.KEEP_UP_WINDOW_S of steps (at least 100), the grace
        liftoff.KEEP_UP_GRACE_S of steps.

    Returns
    -------
    KeepUp
    """
    fs, M = sampling(params)
    return KeepUp(late_age=float(params.get("late_periods", LATE_PERIODS)) * M / fs,
                  landing_time=float(params.get("landing_time", KeepUp().landing_time)),
                  window=max(100, round(KEEP_UP_WINDOW_S * fs / M)), grace=round(KEEP_UP_GRACE_S * fs / M))


def make_allocator(params: dict) -> Allocator:
    """The allocation stage: (11), (12), (18) and the limits of the test bed.

    Parameters
    ----------
    params : dict
        The allocator node's parameters (``h_min``, ``h_max`` in m, ``i_max`` in A, ``a``).

    Returns
    -------
    Allocator
    """
    return Allocator(ControllerModel(), config_from_params(AllocatorConfig, params))
