"""Communication-less velocity estimation of observable UAVs (Algorithm 1, eq:ve).

Without communication a focal UAV cannot be told how fast its neighbours fly. The
paper's answer (Algorithm 1) is the homogeneity assumption: every UAV of the swarm runs
the same control law, so the focal UAV can re-run that law from each observable UAV's
point of view, on the neighbourhood it estimates for it, to predict its desired velocity
``v_d``; the velocity it actually flies follows through the first-order model eq:ve,

    v_e(k+1) = q1 v_e(k) + q2 v_d(k+1),

whose parameters are identified offline by least squares (:func:`fit_first_order`).

Examples
--------
>>> import numpy as np, swarmfly
>>> k = np.arange(200)
>>> v_d = np.stack([np.sign(np.sin(k / 20.0)), np.cos(k / 15.0)], axis=1)
>>> v_e = np.zeros_like(v_d)
>>> for i in range(1, 200):
...     v_e[i] = 0.8 * v_e[i - 1] + 0.2 * v_d[i]
>>> fit = swarmfly.fit_first_order(v_e, v_d)
>>> round(fit.q1, 6), round(fit.q2, 6)
(0.8, 0.2)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._validate import (
    INT32_MAX,
    BuiltFromParams,
    as_array,
    as_covariances,
    as_int_array,
    as_psd_covariances,
    check_allocation,
    check_bool,
    check_int,
    check_period,
    check_scalar,
    check_sigma,
    check_time,
)
from .control import FlockingParams

__all__ = [
    "FirstOrderFit",
    "VelocityEstimates",
    "VelocityEstimator",
    "VelocityEstimatorParams",
    "estimate_desired_velocity",
    "fit_first_order",
]

_FOCAL_RULES = {"paper": "Paper", "candidate": "Candidate"}  # name of the _core.FocalRule

#: Smallest ``model_sigma`` [m/s] (the core's kModelSigmaMin): eq:ve's covariance settles at
#: ``(q2 / (1 - q1))^2 model_sigma^2`` (``model_sigma^2`` at a DC gain of 1), kept a normal,
#: positive definite R.
MODEL_SIGMA_MIN = 1e-9


@dataclass
class VelocityEstimatorParams:
    """Parameters of Algorithm 1 and eq:ve (:class:`VelocityEstimator`).

    Parameters
    ----------
    flocking : FlockingParams
        The swarm's control law (eq:control ...), assumed identical on every UAV (the
        homogeneity assumption of Algorithm 1).
    q1, q2 : float
        Parameters of eq:ve, ``v_e(k+1) = q1 v_e(k) + q2 v_d(k+1)``, identified at the
        period ``dt_model`` (see :func:`fit_first_order` and
        ``experiments/identify_velocity_model.py``). ``0 <= q1 < 1``, ``q2 > 0``, and the
        DC gain ``q2 / (1 - q1)`` at most 10 (1 for a velocity that follows its command).
        ``model_sigma`` and ``initial_sigma`` are at most 1e15 and ``dt_model`` and
        ``max_gap`` at most 1e10 s (the filters' bounds).
    dt_model : float
        Period [s] at which ``q1, q2`` hold. A step of another length uses the same
        continuous model: ``q1' = q1 ** (dt / dt_model)``, ``q2' = g (1 - q1')`` with the DC
        gain ``g = q2 / (1 - q1)``.
    focal_rule : {"paper", "candidate"}
        How the focal UAV f enters an oUAV i's estimated neighbourhood: ``"paper"``
        (Algorithm 1: f is added iff i is in f's own neighbourhood) or ``"candidate"`` (f is
        one more candidate of i's neighbour selection).
    limit_acceleration : bool
        Apply the controller's acceleration limit to ``v_d^i`` as every UAV does to its own
        command: from the previous ``v_d^i``, or at a restart from the bank's velocity over
        the time since the estimator's first step plus ``dt_model`` (the swarm taken to start
        with the observer, from hover).
    model_sigma : float
        Std per axis [m/s] of the homogeneity assumption's own error (hidden neighbours),
        added to the covariance of ``v_d^i``; at least :data:`MODEL_SIGMA_MIN` (1e-9: at 0
        the covariance of eq:ve decayed to a subnormal R the bank refuses).
    spread_covariance : bool
        Propagate the position covariances of i and of its estimated neighbours through the
        control law (first-order divided differences). Off by default: about 7x the
        estimator's cost for no change in the flagship's metrics (docs/model.md).
    initial_sigma : float
        Std per axis [m/s] of a (re)started eq:ve state, which starts from the bank's
        velocity estimate of the oUAV.
    max_gap : float
        Seconds an oUAV may be absent before its eq:ve state restarts (with a relative
        ``1e-9`` of itself and of the stamp for stamps built by adding periods).
    self_id : int
        Id the focal UAV uses for itself inside ``N^i``; must differ from every oUAV id.
    """

    flocking: FlockingParams = field(default_factory=FlockingParams)
    q1: float = 0.8187
    q2: float = 0.1813
    dt_model: float = 0.1
    focal_rule: str = "paper"
    limit_acceleration: bool = True
    model_sigma: float = 0.3
    spread_covariance: bool = False
    initial_sigma: float = 1.0
    max_gap: float = 0.5
    self_id: int = -1

    def __post_init__(self) -> None:
        self.q1 = check_scalar("q1", self.q1, lo=0.0)
        if not self.q1 < 1.0:
            raise ValueError(f"q1: must be < 1 (a stable eq:ve), got {self.q1!r}")
        self.q2 = check_scalar("q2", self.q2, positive=True)
        if not self.q2 <= 10.0 * (1.0 - self.q1):  # q2 = 1e300 sent the estimates to inf
            raise ValueError(
                f"q2: must be <= 10 (1 - q1) = {10.0 * (1.0 - self.q1):g} (a DC gain "
                f"q2 / (1 - q1) of at most 10), got {self.q2!r}"
            )
        self.dt_model = check_period("dt_model", self.dt_model)
        if not isinstance(self.focal_rule, str) or self.focal_rule not in _FOCAL_RULES:
            raise ValueError(
                f"focal_rule: must be one of {sorted(_FOCAL_RULES)}, got {self.focal_rule!r}"
            )
        for name in ("limit_acceleration", "spread_covariance"):
            setattr(self, name, check_bool(name, getattr(self, name)))
        self.model_sigma = check_sigma("model_sigma", self.model_sigma)
        if self.model_sigma < MODEL_SIGMA_MIN:  # the core's kModelSigmaMin
            raise ValueError(
                "model_sigma: must be >= 1e-9 m/s (the error of the homogeneity "
                f"assumption keeps eq:ve's covariance from decaying to zero), got "
                f"{self.model_sigma!r}"
            )
        self.initial_sigma = check_sigma("initial_sigma", self.initial_sigma)
        self.max_gap = check_period("max_gap", self.max_gap)
        self.self_id = check_int("self_id", self.self_id)  # an int64 id
        if not isinstance(self.flocking, FlockingParams):
            raise ValueError(f"flocking: must be a FlockingParams, got {self.flocking!r}")

    def to_core(self) -> Any:
        """The C++ options struct (validated once more on the C++ side)."""
        self.__post_init__()  # re-check fields reassigned since construction
        p = _core.VelocityEstimatorParams()
        p.flocking = self.flocking.to_core()
        p.q1 = self.q1
        p.q2 = self.q2
        p.dt_model = self.dt_model
        p.focal_rule = getattr(_core.FocalRule, _FOCAL_RULES[self.focal_rule])
        p.limit_acceleration = check_bool("limit_acceleration", self.limit_acceleration)
        p.model_sigma = self.model_sigma
        p.spread_covariance = check_bool("spread_covariance", self.spread_covariance)
        p.initial_sigma = self.initial_sigma
        p.max_gap = self.max_gap
        p.self_id = self.self_id
        p.validate()
        return p


@dataclass(frozen=True)
class VelocityEstimates:
    """Output of :meth:`VelocityEstimator.step`, aligned with the input rows.

    Attributes
    ----------
    v : ndarray (m, 2)
        Estimated velocity of each oUAV in its observer's frame L (absolute, not relative)
        [m/s]: eq:ve applied to ``v_d``. Feed it to the observer's neighbour bank as a
        velocity measurement (``h_v = 1``) with covariance ``R``, unless ``restarted``.
    R : ndarray (m, 2, 2)
        Covariance of ``v``.
    v_d : ndarray (m, 2)
        Estimated desired velocity ``v_d^i`` of each oUAV (Algorithm 1's
        estimate_desired_velocity, after the speed and acceleration limits).
    n_neighbourhood : ndarray (m,) int32
        Size of the estimated neighbourhood ``N^i`` the control law used.
    focal_added : ndarray (m,) bool
        The observer itself was in ``N^i``.
    restarted : ndarray (m,) bool
        eq:ve (re)started this step from the bank's velocity (new or long-absent oUAV).
        Such a ``v`` is the bank's own estimate with the bank's own covariance (when
        ``v_cov`` was given): the onboard stack does not fuse it, which would count that
        information twice.
    """

    v: NDArray[np.float64]
    R: NDArray[np.float64]
    v_d: NDArray[np.float64]
    n_neighbourhood: NDArray[np.int32]
    focal_added: NDArray[np.bool_]
    restarted: NDArray[np.bool_]


class VelocityEstimator(BuiltFromParams[VelocityEstimatorParams]):
    """Communication-less velocity estimation of the oUAVs of many focal UAVs (Algorithm 1).

    One estimator per agent (``n_agents`` focal UAVs, e.g. ``B * N`` flattened), each keeping
    the eq:ve state of every oUAV it sees between steps. A step takes every agent's
    surroundings model (its neighbour bank's tracks, RELATIVE to the agent, as its
    controller gets them) as flat arrays, runs in C++ with the GIL released, and returns
    one velocity estimate with a covariance per input row. Nothing but the agents' own
    estimates enters: no other UAV's true state.

    Parameters
    ----------
    params : VelocityEstimatorParams
    n_agents : int
        Number of focal UAVs.

    Examples
    --------
    >>> import numpy as np, swarmfly
    >>> est = swarmfly.VelocityEstimator(swarmfly.VelocityEstimatorParams(), n_agents=1)
    >>> out = est.step(0.0, obs_agent=[0, 0], obs_id=[1, 2],
    ...                obs_p=[[13.0, 0.0], [6.5, 11.26]], obs_v=np.zeros((2, 2)),
    ...                obs_p_cov=np.tile(np.eye(2) * 0.25, (2, 1, 1)),
    ...                v_self=[[5.0, 0.0]], goal_rel=[[500.0, 0.0]])
    >>> out.v.shape, out.R.shape
    ((2, 2), (2, 2, 2))
    """

    def __init__(self, params: VelocityEstimatorParams, n_agents: int) -> None:
        if not isinstance(params, VelocityEstimatorParams):
            raise ValueError(f"params: must be VelocityEstimatorParams, got {params!r}")
        n = check_int("n_agents", n_agents, 1, INT32_MAX)
        # About 2.6 kB per agent's estimator (resident size over 200 000 of them): 2**31 - 1
        # agents had raised MemoryError (std::bad_alloc) from the core.
        check_allocation("n_agents", n * 2600, "the estimators (about 2.6 kB each)")
        p = self._take_params(params, VelocityEstimatorParams)
        self._n = n
        self._core = _core.VelocityEstimatorBatch(p.to_core(), n)

    @property
    def n_agents(self) -> int:
        """Number of focal UAVs."""
        return self._n

    def ids(self, agent: int) -> list[int]:
        """Ids of the oUAVs for which agent ``agent`` holds eq:ve state."""
        a = check_int("agent", agent, 0, self._n - 1)
        return list(self._core.ids(a))

    def reset(self) -> None:
        """Forget every eq:ve state and the time of the first step (the next step is a
        start again)."""
        self._core.reset()

    def step(
        self,
        t: float,
        obs_agent: ArrayLike,
        obs_id: ArrayLike,
        obs_p: ArrayLike,
        obs_v: ArrayLike,
        obs_p_cov: ArrayLike,
        v_self: ArrayLike,
        goal_rel: ArrayLike,
        goal_is_target: ArrayLike | bool = False,
        obs_v_cov: ArrayLike | None = None,
    ) -> VelocityEstimates:
        """Run Algorithm 1 for every agent for the control period ending at ``t``.

        Parameters
        ----------
        t : float
            Time [s], >= 0 (as every component's stamps); must not decrease between calls.
        obs_agent : array (m,) int
            Observer (focal agent index in ``[0, n_agents)``) of each row.
        obs_id : array (m,) int
            Id of the oUAV; unique per agent and different from ``params.self_id``.
        obs_p, obs_v : arrays (m, 2)
            The oUAV's position and velocity RELATIVE to its observer (oUAV minus
            observer), axes of L [m, m/s]: the observer's neighbour-bank estimate.
        obs_p_cov : array (m, 2, 2)
            Covariance of ``obs_p`` (symmetric, positive semi-definite).
        v_self : array (n_agents, 2)
            Each observer's own estimated velocity in its frame L [m/s].
        goal_rel : array (n_agents, 2)
            Goal or target minus the observer's position [m].
        goal_is_target : bool or array (n_agents,) bool
            The goal is a moving target (as for the controller).
        obs_v_cov : array (m, 2, 2), optional
            Covariance of the bank's velocity, used only to start eq:ve of a new oUAV.

        Returns
        -------
        VelocityEstimates
        """
        tt = check_time("t", t)
        agent = as_int_array("obs_agent", obs_agent, (None,))
        m = agent.shape[0]
        ids = as_int_array("obs_id", obs_id, (m,))
        if m and (agent.min() < 0 or agent.max() >= self._n):
            raise ValueError(f"obs_agent: entries must lie in [0, {self._n}), got {agent.tolist()}")
        p = as_array("obs_p", obs_p, (m, 2))
        v = as_array("obs_v", obs_v, (m, 2))
        p_cov = as_psd_covariances("obs_p_cov", obs_p_cov, m)
        v_cov = None if obs_v_cov is None else as_covariances("obs_v_cov", obs_v_cov, m)
        if v_cov is not None and v_cov.ndim == 2:
            v_cov = v_cov[None]
        vs = as_array("v_self", v_self, (self._n, 2))
        goal = as_array("goal_rel", goal_rel, (self._n, 2))
        if isinstance(goal_is_target, (bool, np.bool_)):
            tgt = np.full(self._n, check_bool("goal_is_target", goal_is_target))
        else:
            tgt = np.asarray(goal_is_target)
            if tgt.dtype != bool or tgt.shape != (self._n,):
                raise ValueError(
                    f"goal_is_target: must be a bool or a bool array of shape ({self._n},), "
                    f"got {goal_is_target!r}"
                )
        v_out, R, v_d, n_nb, flags = self._core.step(
            tt, agent, ids, p, v, p_cov, v_cov, vs, goal, tgt.astype(np.uint8)
        )
        return VelocityEstimates(
            v=v_out,
            R=R,
            v_d=v_d,
            n_neighbourhood=n_nb,
            focal_added=(flags & 1).astype(bool),
            restarted=(flags & 2).astype(bool),
        )

    def __repr__(self) -> str:
        return f"VelocityEstimator(n_agents={self._n}, params={self._params!r})"


@dataclass(frozen=True)
class FirstOrderFit:
    """Result of :func:`fit_first_order`: q1, q2 of eq:ve and the fit's statistics.

    Attributes
    ----------
    q1, q2 : float
        Ceres least-squares estimates of eq:ve's parameters.
    q1_closed_form, q2_closed_form : float
        The closed-form (Householder QR) least-squares solution of the same
        overdetermined system; equal to ``q1, q2`` to solver precision, in any units of
        the velocities (the fit scales them by a power of two first).
    q1_std, q2_std : float
        Standard errors ``sqrt(diag(sigma^2 (X^T X)^-1))`` with ``sigma = residual_sigma``.
    q_correlation : float
        Correlation of the two estimates.
    n_equations, n_series : int
        Rows of the stacked system (``sum_j 2 (n_j - 1)``: both axes) and series used.
    residual_rms, residual_sigma, residual_mean, residual_max_abs : float
        Residual ``v_e(k+1) - q1 v_e(k) - q2 v_d(k+1)`` statistics [m/s]; ``residual_sigma``
        divides by ``n_equations - 2`` (unbiased), ``residual_rms`` by ``n_equations``.
    residual_rms_x, residual_rms_y : float
        Per-axis residual RMS [m/s].
    r_squared : float
        ``1 - SSR / SST`` of ``v_e(k+1)``.
    reciprocal_condition : float
        Smallest over largest singular value of the column-scaled design matrix.
    dc_gain : float
        ``q2 / (1 - q1)``: the steady-state ratio ``v_e / v_d`` (1 for a UAV that reaches
        its command).
    ceres_iterations : int
    ceres_termination : str
    residuals : ndarray (n_equations,)
        Stacked residuals: series by series, sample by sample, x then y.
    """

    q1: float
    q2: float
    q1_closed_form: float
    q2_closed_form: float
    q1_std: float
    q2_std: float
    q_correlation: float
    n_equations: int
    n_series: int
    residual_rms: float
    residual_sigma: float
    residual_mean: float
    residual_max_abs: float
    residual_rms_x: float
    residual_rms_y: float
    r_squared: float
    reciprocal_condition: float
    dc_gain: float
    ceres_iterations: int
    ceres_termination: str
    residuals: NDArray[np.float64] = field(repr=False)

    def __repr__(self) -> str:
        return (
            f"FirstOrderFit(q1={self.q1:.6g} +- {self.q1_std:.2g}, q2={self.q2:.6g} +- "
            f"{self.q2_std:.2g}, residual_rms={self.residual_rms:.3g} m/s, "
            f"n_equations={self.n_equations}, n_series={self.n_series})"
        )


def estimate_desired_velocity(
    params: VelocityEstimatorParams,
    obs_id: ArrayLike,
    obs_p: ArrayLike,
    obs_v: ArrayLike,
    obs_p_cov: ArrayLike,
    i: int,
    v_self: ArrayLike,
    goal_rel: ArrayLike,
    goal_is_target: bool = False,
) -> tuple[NDArray[np.float64], list[int], bool]:
    """Algorithm 1's control-law part for one focal UAV and one of its oUAVs (stateless).

    get_nbhd (the controller's neighbour selection from oUAV ``i``'s position over the
    focal UAV's surroundings model without ``i``), tf_to_nb, the focal UAV added by
    ``params.focal_rule``, then eq:control (speed-limited, no acceleration limit, no eq:ve).

    Parameters
    ----------
    params : VelocityEstimatorParams
    obs_id : array (m,) int
        Ids of the focal UAV's oUAVs (unique, not ``params.self_id``).
    obs_p, obs_v : arrays (m, 2)
        Their positions and velocities RELATIVE to the focal UAV [m, m/s].
    obs_p_cov : array (m, 2, 2)
        Covariances of ``obs_p``.
    i : int
        Row of the oUAV whose command is estimated.
    v_self : array (2,)
        The focal UAV's own velocity (unused by the law itself; kept for symmetry).
    goal_rel : array (2,)
        Goal or target minus the focal UAV's position [m].
    goal_is_target : bool

    Returns
    -------
    v_d : ndarray (2,)
        Estimated desired velocity of oUAV ``i`` in L (absolute) [m/s].
    neighbourhood : list of int
        Ids of the estimated ``N^i`` handed to the control law (``params.self_id`` is the
        focal UAV).
    focal_added : bool
        The focal UAV was in the ``N^i`` the law used.
    """
    if not isinstance(params, VelocityEstimatorParams):
        raise ValueError(f"params: must be a VelocityEstimatorParams, got {type(params).__name__}")
    ids = as_int_array("obs_id", obs_id, (None,))
    m = ids.shape[0]
    p = as_array("obs_p", obs_p, (m, 2))
    v = as_array("obs_v", obs_v, (m, 2))
    c = as_psd_covariances("obs_p_cov", obs_p_cov, m)
    ii = check_int("i", i, 0, max(m - 1, 0))
    if m == 0:
        raise ValueError("obs_id: needs at least one oUAV")
    vs = as_array("v_self", v_self, (2,))
    g = as_array("goal_rel", goal_rel, (2,))
    tgt = check_bool("goal_is_target", goal_is_target)
    vd, nb, added = _core.velocity_desired(params.to_core(), ids, p, v, c, ii, vs, g, tgt)
    return np.asarray(vd), [int(k) for k in nb], bool(added)


def _series(name: str, value: Any) -> list[NDArray[np.float64]]:
    """One (n, 2) array, a (k, n, 2) stack, or a sequence of (n_j, 2) arrays, as a list."""
    if isinstance(value, np.ndarray) and value.ndim == 3:
        return [as_array(f"{name}[{j}]", s, (None, 2)) for j, s in enumerate(value)]
    if isinstance(value, np.ndarray) or (
        isinstance(value, Sequence) and len(value) > 0 and np.ndim(value[0]) == 1
    ):
        return [as_array(name, value, (None, 2))]
    if not isinstance(value, Sequence) or len(value) == 0:
        raise ValueError(
            f"{name}: must be an (n, 2) array or a non-empty sequence of them, got {value!r}"
        )
    return [as_array(f"{name}[{j}]", s, (None, 2)) for j, s in enumerate(value)]


def fit_first_order(
    v_e: ArrayLike | Sequence[ArrayLike],
    v_d: ArrayLike | Sequence[ArrayLike],
    *,
    min_reciprocal_condition: float = 1e-8,
    min_equations: int = 3,
) -> FirstOrderFit:
    """Fit q1, q2 of eq:ve by least squares over one or many velocity profiles.

    Every series ``j`` gives ``2 (n_j - 1)`` equations of the overdetermined system the
    paper writes after eq:ve, ``v_e(k+1) = q1 v_e(k) + q2 v_d(k+1)``, for both axes with
    shared ``q1, q2``; they are stacked and solved with Ceres, and cross-checked against
    the closed-form solution (both are returned).

    Parameters
    ----------
    v_e : array (n, 2), array (k, n, 2) or sequence of arrays (n_j, 2)
        Velocity actually flown [m/s], sampled at the control period. Every sample of
        both series finite and at most 1e150 in magnitude (the core's bound on every
        velocity); the fit itself does not depend on their units.
    v_d : same shapes as ``v_e``
        Desired (commanded) velocity [m/s]; ``v_d[k]`` is the command in force between
        samples ``k - 1`` and ``k``.
    min_reciprocal_condition : float
        Refuse data whose column-scaled design matrix has a smaller reciprocal condition.
    min_equations : int
        Refuse fewer equations (>= 3).

    Returns
    -------
    FirstOrderFit

    Raises
    ------
    ValueError
        Naming the field: wrong shape, NaN/inf or beyond 1e150, mismatched series, too short, a constant
        input ``v_d``, or data that cannot separate ``q1`` from ``q2``.
    """
    ve = _series("v_e", v_e)
    vd = _series("v_d", v_d)
    opts = _core.FirstOrderFitOptions()
    opts.min_reciprocal_condition = check_scalar(
        "min_reciprocal_condition", min_reciprocal_condition, positive=True, hi=1.0
    )
    opts.min_equations = check_int("min_equations", min_equations, 3, INT32_MAX)
    d = _core.fit_first_order(ve, vd, opts)
    return FirstOrderFit(**d)
