"""Sensor models: UVDAR mutual perception, IMU, VIO feature tracks, communication, target.

Every number is a dataclass field with a documented default; the defaults come from
``DESIGN.md`` ("Facts for realistic sensor models", from the paper's group: the UVDAR
multirobot simulator, uvdar_core and their VINS-Mono configuration) unless marked as a
modelling choice. Randomness comes only from the :class:`numpy.random.Generator` each
model is given, so a seed fixes every draw.

These NumPy classes are the documented *reference models*. The simulation runs the same
models in C++ (``cpp/src/sensors.cpp``, ``swarmfly._core.SensorSuite``, built from these
dataclasses by their ``to_core()`` and :func:`core_params`); the tests compare the two.

Contract C2 (used by the Q/R tuner) is :class:`UvdarParams` and :meth:`Uvdar.measure`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import (
    MAGNITUDE_MAX,
    as_array,
    check_allocation,
    check_period,
    check_scalar,
    check_time,
)
from ._common import (
    check_bool,
    check_choice,
    check_positive_int,
    check_range,
    pair_search,
    wrap_angle,
)

__all__ = [
    "GROUND_PRESETS",
    "UVDAR_CAMERA_HZ",
    "UVDAR_CLAIM_CONDITION_MAX",
    "UVDAR_MIN_RANGE_LO",
    "UVDAR_RANGE_MAX",
    "UVDAR_SIGMA_MIN",
    "VIO_FEATURES_MAX",
    "Comm",
    "CommMessages",
    "CommParams",
    "Imu",
    "ImuParams",
    "TargetSensor",
    "TargetSensorParams",
    "Uvdar",
    "UvdarParams",
    "Vio",
    "VioOutput",
    "VioParams",
    "core_params",
    "uvdar_rows",
]


def _model_args(
    params: Any, kind: type, rng: Any, n_worlds: Any = 1, n_agents: Any = 1
) -> tuple[int, int]:
    """The checks every reference model's constructor shares: its parameter dataclass, a
    Generator, and batch sizes whose per-agent state fits in memory (a model of 1e9 agents
    had raised NumPy's MemoryError, a None params an AttributeError)."""
    if not isinstance(params, kind):
        raise ValueError(f"params: must be {kind.__name__}, got {type(params).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(
            f"rng: must be a numpy.random.Generator (np.random.default_rng(seed)), got "
            f"{type(rng).__name__}"
        )
    B = check_positive_int("n_worlds", n_worlds)
    N = check_positive_int("n_agents", n_agents)
    check_allocation("n_agents", B * N * 64, "the model's per-agent state (64 bytes each)")
    return B, N


def _batch(name: str, value: ArrayLike, B: int, N: int) -> NDArray[np.float64]:
    """A (B, N, 2) input of a batched reference model: finite, at most 1e150."""
    return as_array(name, value, (B, N, 2), magnitude=True)


# =============================================================================== UVDAR
#: Frame rate of the UVDAR cameras [Hz] (DESIGN: "cameras at 60 Hz"): an estimate needs at
#: least one camera frame, so ``uvdar.rate_hz`` is at most this.
UVDAR_CAMERA_HZ = 60.0

#: Upper bound of every UVDAR length [m] (``max_range``, ``distance_guess_1``, the absolute
#: sigmas): 1 km, far beyond the tens of metres at which UV markers are detected; it keeps
#: the claimed covariances finite.
UVDAR_RANGE_MAX = 1000.0

#: Smallest UVDAR sigma, relative (per metre of distance) or absolute [m]: the double
#: precision epsilon, 2.2e-16. A relative error below it is below the resolution of the
#: distance it scales (use it for a noise-free sensor); it keeps the squared, scaled
#: sigmas of the claimed covariance far from underflow.
UVDAR_SIGMA_MIN = float(np.finfo(np.float64).eps)

#: Smallest ``uvdar.min_range`` [m]: the measured distance, at which the claimed covariance
#: is evaluated, is at least ``min_range``; at 0 a 3-marker row had claimed R = 0.
UVDAR_MIN_RANGE_LO = 0.01

#: Largest ratio of the two claimed UVDAR variances (radial, lateral): the smaller is
#: raised to the larger / this. A thinner ellipse, rotated into L, rounds to an indefinite
#: R (a 2-marker row with ``radial_rel_2 = 1e-12`` had been refused by the stack); the
#: defaults' largest ratio, a single marker's, is about 4,100.
UVDAR_CLAIM_CONDITION_MAX = 1e12

#: Largest ``vio.max_features``: the birth draws' table has ``max_features + 1`` entries
#: (2**31 - 1 had asked for ~16 GiB); a VIO tracker holds hundreds (VINS-Mono: 150-200).
VIO_FEATURES_MAX = 100_000


@dataclass
class UvdarParams:
    """UVDAR mutual perception (ultraviolet markers + UV cameras), contract C2.

    Attributes
    ----------
    rate_hz : float
        Output rate of relative-position estimates [Hz]. Default 10 Hz (DESIGN: "about 10 Hz
        outputs, cameras at 60 Hz"). At most ``UVDAR_CAMERA_HZ`` = 60 Hz (one estimate
        needs at least one camera frame); the rows per period grow with it.
    fov_deg : float
        Horizontal field of view [deg], centred on the heading. Default 320: a 40 deg blind
        spot behind the UAV (the paper's two-camera setup, sec. III).
    max_range : float
        Largest distance at which a UAV is detected [m]. Default 30 m. The UVDAR simulator
        uses ~15 m, but the paper's swarm held d_n = 13-16 m with sigma_d up to 5.5 m and a
        6-UAV triangle lattice of 13 m has second neighbours at 13 sqrt(3) = 22.5 m; with
        15 m half of the neighbour pairs would sit beyond the range and the swarm would
        split. 30 m covers d_des + 3 sigma_d of the real flights, which is what the paper's
        experiment needs to be possible at all. At most ``UVDAR_RANGE_MAX`` = 1 km.
    min_range : float
        Closer than this the markers leave the image [m]. Default 0.5 m; at least
        ``UVDAR_MIN_RANGE_LO`` = 0.01 m (the measured distance is floored at it).
    p_three_markers : float
        Probability that three markers face the camera (otherwise two), before misses.
        Default 0.5 (a UAV shows 2 or 3 of its arm markers depending on its yaw).
    p_marker_miss : float
        Each marker is missed independently with this probability. Default 0.05 (DESIGN).
    p_dropout : float
        Probability that a whole detection is lost (blinking ID not decoded). Default 0.03.
    p_false : float
        Probability that a row is a false detection: an outlier position uniform over the
        field of view and range, reported with a 2-marker covariance. Default 0.005.
    radial_rel_3, lateral_rel_3 : float
        3 markers: radial sigma = ``radial_rel_3 * d`` (0.10), lateral = ``lateral_rel_3 * d``
        (0.012) (DESIGN).
    radial_rel_2, lateral_abs_2 : float
        2 markers: radial sigma = ``radial_rel_2 * d`` (0.20), lateral = ``lateral_abs_2``
        (0.4 m) (DESIGN).
    distance_guess_1 : float
        1 marker: only the bearing is reliable; the distance is this fixed guess [m].
        Default 13 m (d_des: the most likely distance of a neighbour).
    radial_sigma_1 : float
        Claimed radial sigma for a 1-marker observation [m]. Default 10 m (the guess's
        error is of the order of the range).

        Bounds of the six fields above: the relative ones (``*_rel_*``) in
        ``[UVDAR_SIGMA_MIN, 1]`` (up to a sigma equal to the distance, beyond which it is
        no range measurement); ``lateral_abs_2``, ``distance_guess_1`` and
        ``radial_sigma_1`` in ``[UVDAR_SIGMA_MIN, UVDAR_RANGE_MAX]`` m. They keep the
        claimed covariance finite and nonzero.
    radial_bias_rel : float
        Systematic radial error, fraction of d (positive: overestimated), in ``[-0.9, 1]``
        (at most a doubled distance). Default 0.
    non_gaussian : bool
        If true, radial and lateral errors are Student-t with ``t_dof`` degrees of freedom,
        scaled to the same standard deviation (heavy tails, as image-based ranging has).
        Default false.
    t_dof : float
        Degrees of freedom of the heavy-tailed option (> 2). Default 3.
    claim_scale : float
        The claimed covariance is the true model's covariance (at the measured distance)
        times this factor; 1 = an honest sensor. Default 1. In ``[1e-2, 1e2]``: a claimed
        sigma off by at most 10x either way (beyond, the claim no longer describes the
        sensor, and the covariance would under- or overflow).
    """

    rate_hz: float = 10.0
    fov_deg: float = 320.0
    max_range: float = 30.0
    min_range: float = 0.5
    p_three_markers: float = 0.5
    p_marker_miss: float = 0.05
    p_dropout: float = 0.03
    p_false: float = 0.005
    radial_rel_3: float = 0.10
    lateral_rel_3: float = 0.012
    radial_rel_2: float = 0.20
    lateral_abs_2: float = 0.4
    distance_guess_1: float = 13.0
    radial_sigma_1: float = 10.0
    radial_bias_rel: float = 0.0
    non_gaussian: bool = False
    t_dof: float = 3.0
    claim_scale: float = 1.0

    def __post_init__(self) -> None:
        n = "uvdar."
        self.rate_hz = check_scalar(n + "rate_hz", self.rate_hz, positive=True, hi=UVDAR_CAMERA_HZ)
        self.fov_deg = check_scalar(n + "fov_deg", self.fov_deg, positive=True, hi=360.0)
        self.max_range = check_scalar(
            n + "max_range", self.max_range, positive=True, hi=UVDAR_RANGE_MAX
        )
        self.min_range = check_scalar(
            n + "min_range", self.min_range, lo=UVDAR_MIN_RANGE_LO, hi=self.max_range
        )
        for name in ("p_three_markers", "p_marker_miss", "p_dropout", "p_false"):
            setattr(self, name, check_scalar(n + name, getattr(self, name), lo=0.0, hi=1.0))
        for name, hi in (
            ("radial_rel_3", 1.0),
            ("lateral_rel_3", 1.0),
            ("radial_rel_2", 1.0),
            ("lateral_abs_2", UVDAR_RANGE_MAX),
            ("distance_guess_1", UVDAR_RANGE_MAX),
            ("radial_sigma_1", UVDAR_RANGE_MAX),
        ):
            val = check_scalar(n + name, getattr(self, name), lo=UVDAR_SIGMA_MIN, hi=hi)
            setattr(self, name, val)
        self.claim_scale = check_scalar(n + "claim_scale", self.claim_scale, lo=1e-2, hi=1e2)
        self.radial_bias_rel = check_scalar(
            n + "radial_bias_rel", self.radial_bias_rel, lo=-0.9, hi=1.0
        )
        self.non_gaussian = check_bool(n + "non_gaussian", self.non_gaussian)
        self.t_dof = check_scalar(n + "t_dof", self.t_dof, lo=2.0 + 1e-9)

    def to_core(self) -> Any:
        """The C++ parameter struct (``swarmfly._core.UvdarParams``) of the simulation core."""
        from .. import _core

        return _fill(_core.UvdarParams(), self)


class Uvdar:
    """UVDAR relative-position sensor (contract C2).

    Parameters
    ----------
    params : UvdarParams
    rng : numpy.random.Generator

    Examples
    --------
    >>> import numpy as np
    >>> from swarmfly.sim.sensors import Uvdar, UvdarParams
    >>> u = Uvdar(UvdarParams(p_dropout=0, p_marker_miss=0, p_false=0), np.random.default_rng(0))
    >>> vis, z, R = u.measure(np.array([[10.0, 0.0], [-10.0, 0.0]]), np.zeros(2))
    >>> vis.tolist()   # the second UAV is in the blind spot behind the heading
    [True, False]
    """

    def __init__(self, params: UvdarParams, rng: np.random.Generator) -> None:
        _model_args(params, UvdarParams, rng)
        self.params = params
        self.rng = rng

    def _unit_noise(self, n: int) -> NDArray[np.float64]:
        p = self.params
        if p.non_gaussian:
            return self.rng.standard_t(p.t_dof, n) * math.sqrt((p.t_dof - 2.0) / p.t_dof)
        return self.rng.standard_normal(n)

    def measure(
        self, rel: ArrayLike, heading: ArrayLike
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
        """Measure the relative positions of observed UAVs.

        Parameters
        ----------
        rel : (M, 2) float64
            True relative positions observer -> observed (observed minus observer), frame L axes.
        heading : (M,) float64
            Observer heading [rad] (the camera rig's forward direction).

        Returns
        -------
        visible : (M,) bool
            Whether an observation was produced.
        z : (M, 2) float64
            Measured relative position (NaN rows where not visible).
        R : (M, 2, 2) float64
            The covariance the sensor claims for ``z`` (NaN where not visible): radial and
            lateral sigmas of the marker regime, evaluated at the *measured* distance,
            rotated to the measured bearing, times ``claim_scale``.

        Notes
        -----
        Regimes: 3 markers seen -> radial 0.10 d, lateral 0.012 d; 2 -> radial 0.20 d,
        lateral 0.4 m; 1 -> bearing only at the guessed distance ``distance_guess_1``.
        """
        # 1e150 as everywhere: a rel of 1e300 had come back as not visible with z = NaN
        rel = as_array("rel", rel, (None, 2), magnitude=True)
        heading = as_array("heading", heading, (rel.shape[0],), magnitude=True)
        return self._measure(rel, heading)

    def _measure(
        self, rel: NDArray[np.float64], heading: NDArray[np.float64]
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`measure` without input validation (the runner's inputs are trusted)."""
        p = self.params
        M = rel.shape[0]
        rng = self.rng
        d = np.hypot(rel[:, 0], rel[:, 1])
        bearing = np.arctan2(rel[:, 1], rel[:, 0])
        in_fov = np.abs(wrap_angle(bearing - heading)) <= math.radians(p.fov_deg) / 2 + 1e-12
        in_range = (d <= p.max_range) & (d >= p.min_range)
        u = rng.random((6, M))  # one draw for every Bernoulli of every row
        three = u[0] < p.p_three_markers
        miss = u[1:4] < p.p_marker_miss  # markers 1, 2 and (if facing) 3
        seen = 2 + three.astype(np.int64) - miss[0] - miss[1] - (miss[2] & three)
        dropped = u[4] < p.p_dropout
        visible = in_fov & in_range & (seen >= 1) & ~dropped
        false = u[5] < p.p_false
        n_r, n_l = self._unit_noise(2 * M).reshape(2, M)
        safe_d = np.maximum(d, 1e-9)
        # true sigmas per regime
        sr = np.where(seen >= 3, p.radial_rel_3 * d, p.radial_rel_2 * d)
        sl = np.where(seen >= 3, p.lateral_rel_3 * d, p.lateral_abs_2)
        d_meas = np.maximum(d * (1.0 + p.radial_bias_rel) + sr * n_r, p.min_range)
        b_meas = bearing + sl * n_l / safe_d
        one = seen == 1
        d_meas = np.where(one, p.distance_guess_1, d_meas)
        b_meas = np.where(one, bearing + p.lateral_rel_3 * n_l, b_meas)
        # false detections: an outlier anywhere in the field of view and range
        if np.any(false):
            k = int(false.sum())
            half = math.radians(p.fov_deg) / 2
            d_meas[false] = rng.uniform(p.min_range, p.max_range, k)
            b_meas[false] = heading[false] + rng.uniform(-half, half, k)
            seen = np.where(false, 2, seen)
            one = seen == 1
            visible = visible | false
        # claimed covariance at the measured distance
        cr = np.where(seen >= 3, p.radial_rel_3 * d_meas, p.radial_rel_2 * d_meas)
        cl = np.where(seen >= 3, p.lateral_rel_3 * d_meas, p.lateral_abs_2)
        cr = np.where(one, p.radial_sigma_1, cr)
        cl = np.where(one, p.lateral_rel_3 * p.distance_guess_1, cl)
        c, s = np.cos(b_meas), np.sin(b_meas)
        z = np.stack([d_meas * c, d_meas * s], axis=1)
        vr, vl = p.claim_scale * cr**2, p.claim_scale * cl**2
        floor = np.maximum(vr, vl) / UVDAR_CLAIM_CONDITION_MAX  # as the core's measure_row
        vr, vl = np.maximum(vr, floor), np.maximum(vl, floor)
        R = np.empty((M, 2, 2))
        R[:, 0, 0] = vr * c * c + vl * s * s
        R[:, 1, 1] = vr * s * s + vl * c * c
        R[:, 0, 1] = R[:, 1, 0] = (vr - vl) * c * s
        z[~visible] = np.nan
        R[~visible] = np.nan
        return visible, z, R


# =============================================================================== IMU
@dataclass
class ImuParams:
    """Lateral accelerometer.

    Attributes
    ----------
    noise_density : float
        White-noise density [m/s^2/sqrt(Hz)], at most 10. Default 0.08 (DESIGN, Pixhawk-class
        IMU). At the bound a 0.1 s sample's noise is 32 m/s^2, over 3 g: no accelerometer.
    bias_random_walk : float
        Bias random-walk intensity [m/s^3/sqrt(Hz)], at most 1. Default 4e-5 (DESIGN).
    bias_initial_sigma : float
        Standard deviation of the initial bias [m/s^2], at most 10 (about 1 g). Default 0.02
        (a calibrated IMU).
    rate_hz : float
        Sampling rate [Hz]. Default 100 Hz. The sample reported per control period is the
        mean of the samples in it (a pre-filtered acceleration), so its noise sigma is
        ``noise_density / sqrt(dt)``.
    """

    noise_density: float = 0.08
    bias_random_walk: float = 4e-5
    bias_initial_sigma: float = 0.02
    rate_hz: float = 100.0

    def __post_init__(self) -> None:
        self.noise_density = check_scalar(
            "imu.noise_density", self.noise_density, nonnegative=True, hi=10.0
        )
        self.bias_random_walk = check_scalar(
            "imu.bias_random_walk", self.bias_random_walk, nonnegative=True, hi=1.0
        )
        self.bias_initial_sigma = check_scalar(
            "imu.bias_initial_sigma", self.bias_initial_sigma, nonnegative=True, hi=10.0
        )
        self.rate_hz = check_scalar("imu.rate_hz", self.rate_hz, positive=True)

    def to_core(self) -> Any:
        """The C++ parameter struct (``swarmfly._core.ImuParams``)."""
        from .. import _core

        return _fill(_core.ImuParams(), self)


class Imu:
    """Batched IMU of B x N agents: ``a_meas = a_true + bias + white noise``."""

    def __init__(
        self, params: ImuParams, n_worlds: int, n_agents: int, rng: np.random.Generator
    ) -> None:
        n_worlds, n_agents = _model_args(params, ImuParams, rng, n_worlds, n_agents)
        self.params = params
        self.rng = rng
        self.bias = rng.normal(0.0, params.bias_initial_sigma, (n_worlds, n_agents, 2))

    def measure(self, acc_true: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        """Mean measured acceleration over a period of length ``dt`` given the true mean ``(B,N,2)``."""
        acc_true = _batch("acc_true", acc_true, *self.bias.shape[:2])
        dt = check_period("dt", dt)
        p = self.params
        n_samples = max(1, round(p.rate_hz * dt))
        self.bias = self.bias + self.rng.normal(
            0.0, p.bias_random_walk * math.sqrt(dt), self.bias.shape
        )
        sigma = p.noise_density * math.sqrt(p.rate_hz) / math.sqrt(n_samples)
        return acc_true + self.bias + self.rng.normal(0.0, sigma, acc_true.shape)


# =============================================================================== VIO
#: Ground-texture presets for :class:`VioParams` (modelling choices calibrated so that at
#: v_D = 5 m/s textured ground keeps C_f = 200 tracks, grass ~165 tracks of ~1.2 s age with
#: occasional sudden losses -- which with the stack's fusion gives the paper's Table I
#: lambda, mean ~0.82 and minimum ~0.35-0.4 -- and featureless ground ~10 tracks and
#: frequent failures).
GROUND_PRESETS: dict[str, dict[str, float]] = {
    "textured": {
        "capacity": 800.0,
        "blur_speed": 25.0,
        "texture_loss_rate": 0.05,
        "sudden_loss_rate": 0.0,
        "birth_fraction": 0.95,
    },
    "grass": {
        "capacity": 270.0,
        "blur_speed": 12.0,
        "texture_loss_rate": 0.2,
        "sudden_loss_rate": 0.02,
        "birth_fraction": 0.5,
    },
    "featureless": {
        "capacity": 25.0,
        "blur_speed": 6.0,
        "texture_loss_rate": 1.0,
        "sudden_loss_rate": 0.05,
        "birth_fraction": 0.3,
    },
}
#: The fields a ground preset fills, in the order ``VioParams._texture`` returns them.
_TEXTURE_FIELDS = tuple(GROUND_PRESETS["grass"])


@dataclass
class VioParams:
    """VIO (VINS-Mono-like) with a feature-track model.

    Tracks are born from the ground texture and die as they leave the camera footprint or
    lose texture; the model keeps per agent the count ``c_f`` and the age sum
    ``sum_i t_i`` that eq:lambdat needs. Tracking quality ``c_f / C_f`` drives the drift.

    Attributes
    ----------
    ground : str
        ``"textured"``, ``"grass"`` (default; the paper's experiments) or ``"featureless"``:
        fills the five texture fields below (``GROUND_PRESETS``) when they are left unset.
    capacity : float or None
        Features detectable in view at rest (above the detector threshold).
    blur_speed : float or None
        Speed at which motion blur divides the detectable features by e [m/s].
    texture_loss_rate : float or None
        Per-track loss hazard from weak texture [1/s].
    sudden_loss_rate : float or None
        Rate of sudden loss events (light change, glare) [1/s], each killing
        ``sudden_loss_fraction`` of the tracks.
    max_features : int
        C_f, the tracker's maximum. Default 200 (DESIGN, VINS-Mono ``max_cnt``); at most
        ``VIO_FEATURES_MAX`` = 100,000, and in stack mode at most
        ``stack.fusion.max_features`` (the stack refuses larger counts).
    min_features : int
        VIO declared failed below this count, at most ``max_features``. Default 5 (DESIGN).
    footprint : float
        Effective along-track length of the camera's ground footprint [m]: a track dies
        with hazard ``speed / footprint`` as it leaves the image. Default 8 m.
    birth_fraction : float or None
        Fraction of the deficit ``min(capacity(v), C_f) - c_f`` newly detected per tracker
        frame (textured 0.95, grass 0.5, featureless 0.3).
    sudden_loss_fraction : float
        Fraction of tracks killed by a sudden-loss event. Default 0.6.
    reinit_time : float
        After a failure, VIO is declared ok again only after the count has stayed at or
        above ``min_features`` this long [s]; the displacement flown while failed is lost
        (a position jump). Default 1 s.
    vel_noise : float
        White velocity noise at full quality [m/s], at most 10. Default 0.03 m/s.
    acc_noise : float
        White acceleration noise at full quality [m/s^2], at most 10. Default 0.15 m/s^2.
    bias_rw : float
        Velocity-bias random walk at full quality [m/s/sqrt(s)], at most 1. Default 0.01.
    bias_tau : float
        Correlation time of the velocity bias (Gauss-Markov) [s]. Default 20 s.
    quality_floor : float
        Noise and drift scale as ``1 / max(c_f / C_f, quality_floor)``, in [0.001, 1].
        Default 0.05.
    """

    ground: str = "grass"
    capacity: float | None = None
    blur_speed: float | None = None
    texture_loss_rate: float | None = None
    sudden_loss_rate: float | None = None
    max_features: int = 200
    min_features: int = 5
    birth_fraction: float | None = None
    footprint: float = 8.0
    sudden_loss_fraction: float = 0.6
    reinit_time: float = 1.0
    vel_noise: float = 0.03
    acc_noise: float = 0.15
    bias_rw: float = 0.01
    bias_tau: float = 20.0
    quality_floor: float = 0.05

    def __post_init__(self) -> None:
        n = "vio."
        self.ground = check_choice(n + "ground", self.ground, tuple(GROUND_PRESETS))
        for name, val in GROUND_PRESETS[self.ground].items():
            if getattr(self, name) is None:
                setattr(self, name, val)
        self.capacity = check_scalar(n + "capacity", self.capacity, nonnegative=True)
        self.blur_speed = check_scalar(n + "blur_speed", self.blur_speed, positive=True)
        self.texture_loss_rate = check_scalar(
            n + "texture_loss_rate", self.texture_loss_rate, nonnegative=True
        )
        self.sudden_loss_rate = check_scalar(
            n + "sudden_loss_rate", self.sudden_loss_rate, nonnegative=True
        )
        self.max_features = check_positive_int(
            n + "max_features", self.max_features, maximum=VIO_FEATURES_MAX
        )
        self.min_features = check_positive_int(n + "min_features", self.min_features, 0)
        if self.min_features > self.max_features:
            raise ValueError(
                f"{n}min_features: must be <= vio.max_features ({self.max_features}), "
                f"got {self.min_features}"
            )
        for name in ("footprint", "bias_tau"):
            setattr(self, name, check_scalar(n + name, getattr(self, name), positive=True))
        # The noise scales up to 1 / quality_floor: at most 1000x its full-quality value.
        self.quality_floor = check_scalar(n + "quality_floor", self.quality_floor, lo=1e-3, hi=1.0)
        for name in ("birth_fraction", "sudden_loss_fraction"):
            setattr(self, name, check_scalar(n + name, getattr(self, name), lo=0.0, hi=1.0))
        self.reinit_time = check_scalar(n + "reinit_time", self.reinit_time, nonnegative=True)
        # As the IMU's bounds: beyond them the "VIO" is no velocity sensor (and at 1e150 its
        # output overflowed the stack's input check, which named vio_v, not this key).
        for name, hi in (("vel_noise", 10.0), ("acc_noise", 10.0), ("bias_rw", 1.0)):
            setattr(
                self, name, check_scalar(n + name, getattr(self, name), nonnegative=True, hi=hi)
            )

    def _texture(self) -> tuple[float, float, float, float, float]:
        """``capacity, blur_speed, texture_loss_rate, sudden_loss_rate, birth_fraction``, as
        ``__post_init__`` resolved them from ``ground`` (ValueError naming a field set to None
        after construction)."""
        out = []
        for name in _TEXTURE_FIELDS:
            v = getattr(self, name)
            if v is None:
                raise ValueError(
                    f"vio.{name}: is None; give a number, or leave it out when constructing "
                    "VioParams so that the ground preset fills it"
                )
            out.append(float(v))
        return out[0], out[1], out[2], out[3], out[4]

    def to_core(self) -> Any:
        """The C++ parameter struct (``swarmfly._core.VioParams``; ``ground`` is already
        resolved into the five texture fields)."""
        from .. import _core

        return _fill(_core.VioParams(), self, skip=("ground",))


@dataclass
class VioOutput:
    """What VIO reports for one period (arrays ``(B, N, ...)``, agent frame L)."""

    p: NDArray[np.float64]
    v: NDArray[np.float64]
    a: NDArray[np.float64]
    count: NDArray[np.int32]
    age_sum: NDArray[np.float64]
    ok: NDArray[np.bool_]


class Vio:
    """Batched VIO of B x N agents with an aggregated feature-track model.

    Per agent the state is the track count ``c`` and the age sum ``S = sum_i t_i``. Per
    tracker frame of length ``dt``: ``S += c dt``; each track dies independently with
    probability ``1 - exp(-(v / footprint + texture_loss_rate) dt)``; since lifetimes are
    memoryless every live track is equally likely to die, so ``S`` is scaled by the
    survivor fraction (its exact expectation); then ``Binomial(deficit, birth_fraction)``
    tracks of age 0 are born. Sudden losses kill a fraction of the tracks at once.
    """

    def __init__(
        self, params: VioParams, n_worlds: int, n_agents: int, rng: np.random.Generator
    ) -> None:
        n_worlds, n_agents = _model_args(params, VioParams, rng, n_worlds, n_agents)
        self.params = params
        self.rng = rng
        shape = (n_worlds, n_agents)
        cap = min(params._texture()[0], params.max_features)
        self.count = np.full(shape, int(cap), dtype=np.int64)
        self.age_sum = np.zeros(shape)
        self.p = np.zeros((*shape, 2))
        self.bias = np.zeros((*shape, 2))
        self.ok = self.count >= params.min_features
        self._good_for = np.where(self.ok, params.reinit_time, 0.0)

    def step(
        self,
        dp_true: NDArray[np.float64],
        v_true: NDArray[np.float64],
        a_true: NDArray[np.float64],
        dt: float,
    ) -> VioOutput:
        """Advance one tracker frame and report.

        Parameters
        ----------
        dp_true : (B, N, 2)
            True displacement over the period [m].
        v_true, a_true : (B, N, 2)
            True velocity at the end of the period and mean acceleration over it.
        dt : float
            Period [s].
        """
        B, N = self.count.shape
        dp_true = _batch("dp_true", dp_true, B, N)
        v_true = _batch("v_true", v_true, B, N)
        a_true = _batch("a_true", a_true, B, N)
        dt = check_period("dt", dt)
        p = self.params
        rng = self.rng
        speed = np.hypot(v_true[..., 0], v_true[..., 1])
        c = self.count
        self.age_sum = self.age_sum + c * dt
        capacity, blur_speed, texture_loss_rate, sudden_loss_rate, birth_fraction = p._texture()
        hazard = speed / p.footprint + texture_loss_rate
        survive = np.exp(-hazard * dt)
        if sudden_loss_rate > 0:
            event = rng.random(c.shape) < 1.0 - math.exp(-sudden_loss_rate * dt)
            survive = np.where(event, survive * (1.0 - p.sudden_loss_fraction), survive)
        alive = rng.binomial(c, survive)
        frac = np.divide(alive, c, out=np.zeros(c.shape), where=c > 0)
        self.age_sum = self.age_sum * frac
        avail = np.minimum(capacity * np.exp(-speed / blur_speed), p.max_features)
        deficit = np.maximum(np.floor(avail).astype(np.int64) - alive, 0)
        born = rng.binomial(deficit, birth_fraction)
        self.count = np.minimum(alive + born, p.max_features)
        # failure / re-initialisation
        good = self.count >= p.min_features
        self._good_for = np.where(good, self._good_for + dt, 0.0)
        was_ok = self.ok
        self.ok = good & (self._good_for >= p.reinit_time) | (good & was_ok)
        # drift grows as tracking quality falls
        qual = np.maximum(self.count / p.max_features, p.quality_floor)[..., None]
        phi = math.exp(-dt / p.bias_tau)
        q = p.bias_rw * math.sqrt(p.bias_tau / 2.0 * (1.0 - phi * phi))
        n = rng.standard_normal((3, *self.bias.shape)) / qual  # bias, velocity, acceleration
        self.bias = phi * self.bias + q * n[0]
        ok3 = self.ok[..., None]
        self.p = np.where(ok3, self.p + dp_true + self.bias * dt, self.p)
        v = v_true + self.bias + p.vel_noise * n[1]
        a = a_true + p.acc_noise * n[2]
        return VioOutput(
            p=self.p.copy(),
            v=v,
            a=a,
            count=self.count.astype(np.int32),
            age_sum=self.age_sum.copy(),
            ok=self.ok.copy(),
        )


# =============================================================================== comm
@dataclass
class CommParams:
    """Explicit communication of velocities (the paper's "with communication" mode).

    Attributes
    ----------
    enabled : bool
        On or off. Default false (the paper's contribution is flying without it).
    rate_hz : float
        Broadcast rate of each UAV's estimated velocity [Hz]. Default 10 Hz.
    p_loss : float
        Independent loss probability of each packet at each receiver. Default 0.05.
    latency : float
        Delivery delay [s] after the send instant. Default 0.05 s. A message is stamped
        with the time of its payload, the sender's estimate at the start of the period it is
        sent in (the stack's last output), not with its send instant.
    max_range : float
        Radio range [m]. Default inf (a mesh network over a 200 m field).
    """

    enabled: bool = False
    rate_hz: float = 10.0
    p_loss: float = 0.05
    latency: float = 0.05
    max_range: float = math.inf

    def __post_init__(self) -> None:
        self.enabled = check_bool("comm.enabled", self.enabled)
        self.rate_hz = check_scalar("comm.rate_hz", self.rate_hz, positive=True)
        self.p_loss = check_scalar("comm.p_loss", self.p_loss, lo=0.0, hi=1.0)
        self.latency = check_scalar("comm.latency", self.latency, nonnegative=True)
        self.max_range = check_range("comm.max_range", self.max_range)

    def to_core(self) -> Any:
        """The C++ parameter struct (``swarmfly._core.CommParams``)."""
        from .. import _core

        return _fill(_core.CommParams(), self)


@dataclass
class CommMessages:
    """Messages delivered in one period, sparse K rows (contract C3 ``comm_*`` fields)."""

    world: NDArray[np.int32]
    receiver: NDArray[np.int32]
    sender: NDArray[np.int32]
    t: NDArray[np.float64]
    v: NDArray[np.float64]

    @staticmethod
    def empty() -> CommMessages:
        """No messages."""
        z = np.zeros(0, dtype=np.int32)
        return CommMessages(z, z.copy(), z.copy(), np.zeros(0), np.zeros((0, 2)))


class Comm:
    """Broadcast of velocities with rate, loss, latency and range (all-pairs within range)."""

    def __init__(
        self, params: CommParams, n_worlds: int, n_agents: int, rng: np.random.Generator
    ) -> None:
        n_worlds, n_agents = _model_args(params, CommParams, rng, n_worlds, n_agents)
        if params.enabled and not math.isfinite(params.max_range) and n_agents > 1000:
            raise ValueError(
                f"comm.max_range: set a finite radio range for {n_agents} UAVs "
                "(all-pairs messaging grows as N^2)"
            )
        self.params = params
        self.rng = rng
        self.phase = rng.uniform(0.0, 1.0 / params.rate_hz, (n_worlds, n_agents))
        self._pending: list[tuple[NDArray[np.float64], CommMessages]] = []

    def step(
        self, t_prev: float, t: float, p: NDArray[np.float64], v_send: NDArray[np.float64]
    ) -> CommMessages:
        """Send the messages due in ``(t_prev, t]`` and deliver those that have arrived by ``t``.

        ``v_send`` is each UAV's own velocity estimate at ``t_prev`` (what it would broadcast,
        stamped ``t_prev``), ``p`` the true positions (for the radio range only).
        """
        t_prev, t = check_time("t_prev", t_prev), check_time("t", t)
        if t < t_prev:
            raise ValueError(f"t: must be >= t_prev = {t_prev!r}, got {t!r}")
        B, N = self.phase.shape
        p = _batch("p", p, B, N)
        v_send = _batch("v_send", v_send, B, N)
        prm = self.params
        if not prm.enabled:
            return CommMessages.empty()
        rate = prm.rate_hz
        k_hi = np.floor((t - self.phase) * rate)
        k_lo = np.floor((t_prev - self.phase) * rate)
        fires = k_hi > k_lo  # at least one send instant in the period: send the latest
        if np.any(fires):
            w, i, j = pair_search(p, prm.max_range)
            keep = fires[w, i]
            w, i, j = w[keep], i[keep], j[keep]
            sent = self.rng.random(w.shape[0]) >= prm.p_loss
            w, i, j = w[sent], i[sent], j[sent]
            t_send = self.phase[w, i] + k_hi[w, i] / rate
            msg = CommMessages(
                world=w.astype(np.int32),
                receiver=j.astype(np.int32),
                sender=i.astype(np.int32),
                t=np.full(w.shape[0], t_prev),  # the payload's time: the estimate at t_prev
                v=v_send[w, i].copy(),
            )
            self._pending.append((t_send + prm.latency, msg))
        out: list[CommMessages] = []
        rest: list[tuple[NDArray[np.float64], CommMessages]] = []
        for arrival, msg in self._pending:
            due = arrival <= t + 1e-12
            if np.all(due):
                out.append(msg)
            else:
                if np.any(due):
                    out.append(_take(msg, due))
                rest.append((arrival[~due], _take(msg, ~due)))
        self._pending = rest
        if not out:
            return CommMessages.empty()
        return CommMessages(
            world=np.concatenate([m.world for m in out]),
            receiver=np.concatenate([m.receiver for m in out]),
            sender=np.concatenate([m.sender for m in out]),
            t=np.concatenate([m.t for m in out]),
            v=np.concatenate([m.v for m in out]),
        )


def _take(m: CommMessages, mask: NDArray[np.bool_]) -> CommMessages:
    return CommMessages(m.world[mask], m.receiver[mask], m.sender[mask], m.t[mask], m.v[mask])


# =============================================================================== target
@dataclass
class TargetSensorParams:
    """Relative position of the target UAV as sensed by each swarm UAV.

    The paper emulated this onboard perception with GNSS (sec. III-A), so by default every
    UAV sees the target at every period with small isotropic noise.

    Attributes
    ----------
    sigma0 : float
        Noise sigma at zero distance [m], in [``UVDAR_SIGMA_MIN``, 1 km]. Default 0.3 m.
    sigma_rel : float
        Noise sigma growth per metre of distance, at most 1 (a sigma equal to the
        distance). Default 0.02.
    max_range : float
        Detection range [m]. Default inf.
    p_miss : float
        Probability of a missed detection per period. Default 0.
    """

    sigma0: float = 0.3
    sigma_rel: float = 0.02
    max_range: float = math.inf
    p_miss: float = 0.0

    def __post_init__(self) -> None:
        self.sigma0 = check_scalar("target_sensor.sigma0", self.sigma0, lo=UVDAR_SIGMA_MIN, hi=1e3)
        self.sigma_rel = check_scalar(
            "target_sensor.sigma_rel", self.sigma_rel, nonnegative=True, hi=1.0
        )
        self.max_range = check_range("target_sensor.max_range", self.max_range)
        self.p_miss = check_scalar("target_sensor.p_miss", self.p_miss, lo=0.0, hi=1.0)

    def to_core(self) -> Any:
        """The C++ parameter struct (``swarmfly._core.TargetSensorParams``)."""
        from .. import _core

        return _fill(_core.TargetSensorParams(), self)


class TargetSensor:
    """Noisy relative position of the target, batched ``(B, N)``."""

    def __init__(self, params: TargetSensorParams, rng: np.random.Generator) -> None:
        _model_args(params, TargetSensorParams, rng)
        self.params = params
        self.rng = rng

    def measure(
        self, rel: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Return ``z (B,N,2)``, ``R (B,N,2,2)``, ``seen (B,N)`` for true ``rel`` (target - UAV).

        Unseen rows (and all rows when ``rel`` is NaN: no target) have NaN ``z`` and an
        identity ``R`` (a valid matrix the stack must ignore because ``seen`` is false).
        """
        rel = as_array("rel", rel, (None, None, 2), finite=False)
        if not np.all(np.isnan(rel) | (np.abs(rel) <= MAGNITUDE_MAX)):
            raise ValueError("rel: must be NaN (no target) or finite and at most 1e150")
        p = self.params
        d = np.hypot(rel[..., 0], rel[..., 1])
        finite = np.isfinite(d)
        sigma = p.sigma0 + p.sigma_rel * np.where(finite, d, 0.0)
        seen = finite & (np.where(finite, d, np.inf) <= p.max_range)
        seen &= self.rng.random(d.shape) >= p.p_miss
        z = rel + self.rng.normal(0.0, 1.0, rel.shape) * sigma[..., None]
        z[~seen] = np.nan
        R = np.zeros((*d.shape, 2, 2))
        var = np.where(seen, sigma**2, 1.0)
        R[..., 0, 0] = var
        R[..., 1, 1] = var
        return z, R, seen


def core_params(
    uvdar: UvdarParams,
    imu: ImuParams,
    vio: VioParams,
    comm: CommParams,
    target: TargetSensorParams,
    v_max: float,
) -> Any:
    """The C++ ``swarmfly._core.SensorParams`` of the simulation's sensor suite.

    ``v_max`` (the UAVs' speed bound) sizes the UVDAR pair search: pairs are searched within
    ``max_range + 2 v_max dt`` at the end of the period.
    """
    from .. import _core

    p = _core.SensorParams()
    p.uvdar, p.imu, p.vio, p.comm, p.target = (x.to_core() for x in (uvdar, imu, vio, comm, target))
    p.v_max = check_scalar("dynamics.v_max", v_max, nonnegative=True)
    p.validate()
    return p


def uvdar_rows(
    uvdar: Uvdar,
    phase: NDArray[np.float64],
    p_prev: NDArray[np.float64],
    p: NDArray[np.float64],
    heading_prev: NDArray[np.float64],
    heading: NDArray[np.float64],
    t_prev: float,
    t: float,
    v_max: float,
) -> dict[str, NDArray[Any]]:
    """Reference UVDAR rows of one period ``(t_prev, t]`` for B x N agents (NumPy).

    The simulation runs the same model in C++ (``swarmfly._core.SensorSuite``); this is its
    documented reference. Each observer samples at its own instants ``phase + k / rate_hz``
    inside the period; positions and headings are interpolated linearly to the instant
    (heading along the shorter arc); pairs are searched within ``max_range + 2 v_max dt``
    at ``t`` and kept where the interpolated distance is within ``max_range``; each kept
    pair goes through :meth:`Uvdar.measure`. Rows are sorted by (world, observer, time,
    observed).

    Parameters
    ----------
    uvdar : Uvdar
    phase : (B, N) float64
        Sampling phase of each observer [s].
    p_prev, p : (B, N, 2) float64
        Positions at ``t_prev`` and ``t``.
    heading_prev, heading : (B, N) float64
    t_prev, t : float
    v_max : float
        Speed bound of the UAVs [m/s].

    Returns
    -------
    dict
        The ``obs_*`` fields of a :class:`~swarmfly.sim.frames.SensorFrame`.
    """
    prm = uvdar.params
    dt = t - t_prev
    N = p.shape[1]
    margin = 2.0 * v_max * dt
    w, i, j = pair_search(p, prm.max_range + margin)
    a, b = w * N + i, w * N + j  # flat indices: observer, observed
    rate = prm.rate_hz
    ph = phase.ravel()
    k_lo = np.floor((t_prev - ph) * rate)
    n_samp = (np.floor((t - ph) * rate) - k_lo).astype(np.int64)
    p0 = p_prev.reshape(-1, 2)
    dp = (p - p_prev).reshape(-1, 2)
    psi0 = heading_prev.ravel()
    dpsi = wrap_angle(heading - heading_prev).ravel()
    r_max2 = prm.max_range**2
    parts = []
    n_slots = int(n_samp.max(initial=0))
    for slot in range(n_slots):
        if n_slots == 1:
            aa, bb = a, b
        else:
            has = n_samp[a] > slot
            aa, bb = a[has], b[has]
        s = ph[aa] + (k_lo[aa] + 1 + slot) / rate
        f = ((s - t_prev) / dt)[:, None]
        rel = (p0[bb] - p0[aa]) + f * (dp[bb] - dp[aa])
        keep = rel[:, 0] ** 2 + rel[:, 1] ** 2 <= r_max2  # the sensor would see none beyond
        aa, bb, s, rel = aa[keep], bb[keep], s[keep], rel[keep]
        psi = psi0[aa] + f[keep, 0] * dpsi[aa]
        parts.append((aa, bb, s, rel, psi))
    if not parts:
        aa = bb = np.zeros(0, dtype=np.intp)
        s = np.zeros(0)
        rel = np.zeros((0, 2))
        psi = np.zeros(0)
    else:
        aa, bb, s, rel, psi = (np.concatenate(x) for x in zip(*parts))
    vis, z, R = uvdar._measure(rel, psi)
    aa, bb, s, z, R = aa[vis], bb[vis], s[vis], z[vis], R[vis]
    if n_slots > 1:  # pairs come sorted by (world, observer, observed) within a slot
        order = np.lexsort((bb, s, aa))
        aa, bb, s, z, R = aa[order], bb[order], s[order], z[order], R[order]
    wo = aa // N
    return {
        "obs_world": wo.astype(np.int32),
        "obs_observer": (aa - wo * N).astype(np.int32),
        "obs_observed": (bb - wo * N).astype(np.int32),
        "obs_t": s,
        "obs_z": np.ascontiguousarray(z),
        "obs_R": np.ascontiguousarray(R),
    }


def _fill(core: Any, params: Any, skip: tuple[str, ...] = ()) -> Any:
    """Copy every field of a params dataclass onto its C++ struct and validate it there.

    The dataclass's own checks run first again: a field reassigned since construction
    (e.g. to a string) gets the named ValueError, not a pybind11 TypeError."""
    params.__post_init__()
    for f in fields(params):
        if f.name not in skip:
            setattr(core, f.name, getattr(params, f.name))
    core.validate()
    return core


def params_doc(cls: type) -> dict[str, Any]:
    """Defaults of a params dataclass as a dict (for docs and ``swarmfly presets --show``)."""
    return {f.name: getattr(cls(), f.name) for f in fields(cls)}
