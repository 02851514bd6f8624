# SPDX-License-Identifier: Apache-2.0
"""Stability of the delayed closed loop: driver PI, vehicle, both links and the observers.

The Lambert-W analysis of :mod:`fcev_observer.stability` covers the observer's error
system alone. In the coupled test the observers sit inside a loop: the driver's PI at
site 1 turns the estimated speed into a torque demand, the link carries it to site 2
(delay ``t_12``), its observer gives the motors their torque, the vehicle answers with a
speed, and the link back (delay ``t_21``) and the speed observer close the loop. This
module judges that loop, linearised, exactly as the offline engine steps it.

Notes
-----
Derivation and units: ``docs/stability.md``. Step ``dt`` [s], ``D_i = ceil(t_i/dt)`` [-]
steps of delay per direction (a sample sent at step ``j`` arrives by ``t_{j+D}`` and is
first used at step ``j+D+1``), ``mu_i = dt lambda_i`` [-]. Deviations from an operating
point, with ``e = -v_hat`` (the reference speed and the feed-forward are inputs):

* driver (site 1): ``T_k = K_i z_k - K_p v_hat_k``, ``z_{k+1} = z_k - dt v_hat_k``;
* vehicle (site 2, explicit Euler): ``v_{k+1} = (1 - a dt) v_k + b dt T_hat_k`` with
  ``b = F_T/(m delta)`` [m/s^2 per N m] and ``a = rho C_d A v_0/(m delta)`` [1/s]; the
  force per torque ``F_T`` [1/m] of the site-2 kernel is ``i eta_t / r`` when the
  motors drive (regime ``drive``) and ``i / (eta_t r)`` when they brake (regime
  ``brake``: regeneration and friction brakes give the same wheel force per demand);
* observer (both directions, :mod:`fcev_observer.compensator_kernels`):
  ``x_hat_{k+1} = x_hat_k + (x_{k-D} - x_{k-D-1}) - mu (x_hat_{k-D} - x_{k-D})``, or
  the hold ``x_hat_{k+1} = x_{k-D}`` (compensator ``none``).

In ``z`` the observer is ``G(z) = ((1 + mu) z - 1) / (z (z^{D+1} - z^D + mu))`` (the hold:
``z^{-(D+1)}``), the driver ``C(z) = K_p + K_i dt/(z - 1)``, the vehicle
``P(z) = b dt/(z - 1 + a dt)``. With ``G_i = N_i/E_i`` the loop
``1 + C P G_1 G_2 = 0`` has the characteristic polynomial

    chi(z) = (z - 1)(z - 1 + a dt) E_1(z) E_2(z) + b dt (K_p (z - 1) + K_i dt) N_1(z) N_2(z).

Its roots are the non-zero eigenvalues of the loop's step map (:func:`loop_matrix`),
so the sampled loop is stable iff they all lie inside the unit circle. This is the exact
criterion of the linearised engine; ``s = ln(z)/dt`` [1/s] maps a root to the ``s``
plane. The power signals (power request to site 1, source power to site 2) do not feed
back into the loop (site 2 does not limit its motors by the source power; the ECU's SOC
correction is local and undelayed): their observers add their error systems
``z^{D+1} - z^D + mu = 0``, stable iff ``0 < lambda < (2/dt) sin(pi/(2(2D + 1)))``
(:func:`error_system_limit`), which tends to ``pi/(2 t_d)`` as ``dt -> 0``.

In continuous time (``dt -> 0``, delays ``tau_i``) the same loop has the characteristic
quasi-polynomial (:func:`quasi_polynomial`)

    Delta(s) = s (s + a) d_1(s) d_2(s) + b (K_p s + K_i) n_1(s) n_2(s),
    d_i = s + lambda_i e^{-s tau_i},   n_i = (s + lambda_i) e^{-s tau_i}

(hold: ``d_i = 1``, ``n_i = e^{-s tau_i}``), retarded (the highest power ``s^4`` carries
no delay); :func:`continuous_roots` refines its rightmost roots by Newton's method from
the discrete ones. Removing the loop (``K_p = K_i = 0``) leaves the error systems
``s + lambda e^{-s tau} = 0`` of :mod:`fcev_observer.stability`.

Stable gain ranges (:func:`stable_lambda_ranges`), one ``lambda`` for every observer:
``chi`` is quadratic in ``mu``, ``chi = A(z) + mu B(z) + mu^2 C(z)``. A root crosses the
unit circle at ``z = e^{j theta}`` for a real ``mu`` iff ``Im(C* A) + mu Im(C* B) = 0``
and ``Re(C* A) + mu Re(C* B) + mu^2 |C|^2 = 0``; eliminating ``mu`` leaves one real
equation in ``theta`` (D-subdivision), solved on a fine grid of ``(0, pi)`` and at
``theta = pi``. The crossing gains cut ``lambda > 0`` into intervals of constant
stability, each judged by the spectral radius at its midpoint.

References
----------
Neimark, Yu. I., "D-subdivisions and spaces of quasi-polynomials", Prikl. Mat. Mekh. 13
(1949) 349-380.
Michiels, W. and Niculescu, S.-I., *Stability and Stabilization of Time-Delay Systems*,
SIAM, 2007, ch. 1-2 (spectrum of retarded systems, stability crossing curves).
Breda, D., Maset, S. and Vermiglio, R., *Stability of Linear Delay Differential
Equations*, Springer, 2015 (discretisation of the delay operator: the sampled loop's
step map is such a discretisation, exact for the engine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as poly
from scipy.optimize import brentq

from fcev_site1.site import Site1Params
from fcev_site2.params import Site2Params
from fcev_site2.vehicle import drive_force

from .errors import CHECKS, ParameterError

__all__ = [
    'REGIMES',
    'LoopParams',
    'LoopReport',
    'RegimeResult',
    'analyse_loop',
    'characteristic_polynomial',
    'continuous_roots',
    'delay_steps',
    'error_system_limit',
    'loop_matrix',
    'loop_roots',
    'observer_response',
    'quasi_polynomial',
    'stable_lambda_ranges',
]

#: Linear regimes of the vehicle's force law: the motors drive (``F = T i eta_t / r``) or
#: brake (``F = T i / (eta_t r)``, regeneration and friction brakes alike).
REGIMES: tuple[str, ...] = ('drive', 'brake')


@dataclass(frozen=True)
class LoopParams:
    """Linearised loop data (build with :meth:`from_sites`).

    Attributes
    ----------
    kp_nm_per_mps : float
        Driver proportional gain K_p [N m/(m/s)].
    ki_nm_per_m : float
        Driver integral gain K_i [N m/m].
    effective_mass_kg : float
        ``m delta`` of the vehicle at site 2 [kg].
    drive_force_per_torque : float
        Wheel force per motor torque while driving, ``i eta_t / r`` [1/m].
    brake_force_per_torque : float
        Wheel force per (negative) torque demand while braking, ``i / (eta_t r)`` [1/m].
    drag_n_per_mps2 : float
        ``1/2 rho C_d A`` [N/(m/s)^2]; the drag's slope at ``v_0`` is twice this times ``v_0``.
    step_s : float
        Engine step dt [s].
    """

    kp_nm_per_mps: float
    ki_nm_per_m: float
    effective_mass_kg: float
    drive_force_per_torque: float
    brake_force_per_torque: float
    drag_n_per_mps2: float
    step_s: float

    def __post_init__(self) -> None:
        CHECKS.number(self.kp_nm_per_mps, 'kp_nm_per_mps', 'N*m/(m/s)', 0.0)
        CHECKS.number(self.ki_nm_per_m, 'ki_nm_per_m', 'N*m/m', 0.0)
        CHECKS.number(self.effective_mass_kg, 'effective_mass_kg', 'kg', 0.0, low_open=True)
        CHECKS.number(
            self.drive_force_per_torque, 'drive_force_per_torque', '1/m', 0.0, low_open=True
        )
        CHECKS.number(
            self.brake_force_per_torque, 'brake_force_per_torque', '1/m', 0.0, low_open=True
        )
        CHECKS.number(self.drag_n_per_mps2, 'drag_n_per_mps2', 'N/(m/s)^2', 0.0)
        CHECKS.number(self.step_s, 'step_s', 's', 0.0, 1.0, low_open=True)

    @classmethod
    def from_sites(
        cls,
        site1: Site1Params | None = None,
        site2: Site2Params | None = None,
        step_s: float = 0.01,
    ) -> LoopParams:
        """Loop data from the site parameters (defaults: the ``default`` presets).

        The driver gains come from ``site1.driver``, the vehicle from ``site2.vehicle``;
        the force per torque is the site-2 kernel's own force law
        (:func:`fcev_site2.vehicle.drive_force` at ``T = +1`` and ``T = -1`` N m).
        """
        s1 = Site1Params() if site1 is None else site1
        s2 = Site2Params() if site2 is None else site2
        v = s2.vehicle
        law = (v.transmission_ratio, v.transmission_efficiency, v.tyre_radius_m)
        return cls(
            kp_nm_per_mps=s1.driver.kp_nm_per_mps,
            ki_nm_per_m=s1.driver.ki_nm_per_m,
            effective_mass_kg=v.mass_kg * v.rotational_mass_factor,
            drive_force_per_torque=float(drive_force(1.0, *law)),
            brake_force_per_torque=-float(drive_force(-1.0, *law)),
            drag_n_per_mps2=0.5 * v.air_density_kg_m3 * v.drag_coefficient * v.frontal_area_m2,
            step_s=float(step_s),
        )

    def plant(self, regime: str, speed_mps: float) -> tuple[float, float]:
        """``(b, a)``: acceleration per torque [m/s^2 per N m] and drag pole [1/s].

        Parameters
        ----------
        regime : str
            ``drive`` or ``brake`` (:data:`REGIMES`).
        speed_mps : float
            Operating speed v_0 [m/s], >= 0.
        """
        CHECKS.choice(regime, 'regime', REGIMES)
        v0 = CHECKS.number(speed_mps, 'speed', 'm/s', 0.0, 100.0)
        f_t = self.drive_force_per_torque if regime == 'drive' else self.brake_force_per_torque
        m = self.effective_mass_kg
        return f_t / m, 2.0 * self.drag_n_per_mps2 * v0 / m


def delay_steps(delay_s: float, step_s: float) -> int:
    """Steps ``D = ceil(t_d/dt)`` [-] until a sample has arrived (delay ``t_d`` >= 0 [s])."""
    td = CHECKS.number(delay_s, 'delay', 's', 0.0, 60.0)
    dt = CHECKS.number(step_s, 'step_s', 's', 0.0, 1.0, low_open=True)
    return int(math.ceil(td / dt - 1e-9))


def _check_lambda(lam: float | None, name: str = 'lambda') -> float | None:
    """``None`` (hold) or a finite gain != 0 [1/s] (a negative one is unstable, not refused)."""
    if lam is None:
        return None
    value = CHECKS.number(lam, name, '1/s', -1e6, 1e6)
    if value == 0.0:
        raise ParameterError(name, lam, '1/s', 'a number in [-1e+06, 1e+06] other than 0')
    return value


def error_system_limit(delay_s: float, step_s: float) -> float:
    """Largest stable gain of one sampled observer's error system [1/s].

    ``z^D (z - 1) + dt lambda = 0`` has a root on the unit circle first at
    ``theta = pi/(2D + 1)``, where ``dt lambda = |z - 1| = 2 sin(theta/2)``; hence
    stable iff ``0 < lambda < (2/dt) sin(pi/(2(2D + 1)))`` (``D = 0``: ``1/dt``),
    which tends to ``pi/(2 t_d)`` as ``dt -> 0``.
    """
    d = delay_steps(delay_s, step_s)
    return 2.0 / step_s * math.sin(math.pi / (2.0 * (2 * d + 1)))


def _observer_polys(steps: int, lam: float | None, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of ``G(z)`` (ascending coefficients)."""
    steps = CHECKS.number(steps, 'steps', '-', 0, 100000, integer=True)
    if lam is None:
        den = np.zeros(steps + 2)
        den[steps + 1] = 1.0
        return np.array([1.0]), den
    mu = dt * lam
    den = np.zeros(steps + 3)
    den[1] += mu
    den[steps + 1] -= 1.0
    den[steps + 2] += 1.0
    return np.array([-1.0, 1.0 + mu]), den


def characteristic_polynomial(
    params: LoopParams,
    steps: tuple[int, int],
    lambdas: tuple[float | None, float | None],
    regime: str = 'brake',
    speed_mps: float = 0.0,
) -> np.ndarray:
    """Coefficients of ``chi(z)`` (module notes), ascending powers ``z^0 .. z^n``.

    Parameters
    ----------
    params : LoopParams
        Loop data.
    steps : tuple[int, int]
        ``(D_12, D_21)`` delay steps of torque demand and vehicle speed [-].
    lambdas : tuple
        Observer gains ``(lambda_12, lambda_21)`` [1/s]; ``None`` for the hold.
    regime : str
        ``drive`` or ``brake``.
    speed_mps : float
        Operating speed v_0 [m/s].
    """
    b, a = params.plant(regime, speed_mps)
    dt = params.step_s
    n1, e1 = _observer_polys(steps[0], _check_lambda(lambdas[0], 'lambda_12'), dt)
    n2, e2 = _observer_polys(steps[1], _check_lambda(lambdas[1], 'lambda_21'), dt)
    loop_den = poly.polymul([-1.0, 1.0], [a * dt - 1.0, 1.0])
    driver = np.array([params.ki_nm_per_m * dt - params.kp_nm_per_mps, params.kp_nm_per_mps])
    return poly.polyadd(
        poly.polymul(poly.polymul(loop_den, e1), e2),
        b * dt * poly.polymul(poly.polymul(driver, n1), n2),
    )


def loop_matrix(
    params: LoopParams,
    steps: tuple[int, int],
    lambdas: tuple[float | None, float | None],
    regime: str = 'brake',
    speed_mps: float = 0.0,
) -> np.ndarray:
    """Step map ``x_{k+1} = M x_k`` of the linearised engine loop.

    State: driver integral ``z_k`` [m], speed ``v_k`` [m/s], per direction the samples
    sent ``x_{k-1} .. x_{k-1-D}`` and (sliding observer) the estimates
    ``x_hat_k .. x_hat_{k-D}``, torque demand first, then speed. The order of the
    operations is the engine's (:mod:`fcev_bringup.engine`): both sites step with the
    estimates for ``t_k``, then the observers take the samples that arrived by ``t_k``
    and estimate ``t_{k+1}``.
    """
    b, a = params.plant(regime, speed_mps)
    dt = params.step_s
    lam = (_check_lambda(lambdas[0], 'lambda_12'), _check_lambda(lambdas[1], 'lambda_21'))
    d = tuple(CHECKS.number(x, 'steps', '-', 0, 100000, integer=True) for x in steps)
    n = 2
    hist = []  # first index of the sample history per direction
    est = []  # first index of the estimate history per direction (None: hold)
    for i in range(2):
        hist.append(n)
        n += d[i] + 1
        est.append(None if lam[i] is None else n)
        n += 0 if lam[i] is None else d[i] + 1
    m = np.zeros((n, n))

    def estimate_now(i: int) -> np.ndarray:
        row = np.zeros(n)
        if est[i] is None:
            row[hist[i] + d[i]] = 1.0  # hold: x_{k-1-D}
        else:
            row[est[i]] = 1.0  # x_hat_k
        return row

    speed_hat = estimate_now(1)
    torque = -params.kp_nm_per_mps * speed_hat
    torque[0] += params.ki_nm_per_m
    m[0] = -dt * speed_hat
    m[0, 0] += 1.0
    m[1] = b * dt * estimate_now(0)
    m[1, 1] += 1.0 - a * dt
    speed = np.zeros(n)
    speed[1] = 1.0
    sent = (torque, speed)
    for i in range(2):
        h = hist[i]
        m[h] = sent[i]
        for j in range(1, d[i] + 1):
            m[h + j, h + j - 1] = 1.0
        if est[i] is None:
            continue
        e = est[i]
        newest = sent[i] if d[i] == 0 else np.eye(n)[h + d[i] - 1]  # x_{k-D}
        before = np.eye(n)[h + d[i]]  # x_{k-D-1}
        mu = dt * lam[i]
        m[e] = estimate_now(i) + newest - before + mu * newest
        m[e, e + d[i]] -= mu  # x_hat_{k-D}
        for j in range(1, d[i] + 1):
            m[e + j, e + j - 1] = 1.0
    return m


def loop_roots(
    params: LoopParams,
    steps: tuple[int, int],
    lambdas: tuple[float | None, float | None],
    regime: str = 'brake',
    speed_mps: float = 0.0,
) -> np.ndarray:
    """Roots of ``chi(z)``, largest modulus first (conjugate pairs: positive imaginary first)."""
    z = poly.polyroots(characteristic_polynomial(params, steps, lambdas, regime, speed_mps))
    order = np.lexsort((-z.imag, -np.round(np.abs(z), 12)))
    return z[order]


def _to_s(z: complex, dt: float) -> complex:
    return complex(np.log(complex(z))) / dt if z != 0 else complex(-math.inf, 0.0)


def observer_response(lam: float | None, steps: int, step_s: float, frequency_hz: float) -> complex:
    """``G(e^{j omega dt})`` of one sampled observer at ``frequency_hz`` [Hz] (module notes)."""
    num, den = _observer_polys(steps, _check_lambda(lam), step_s)
    z = np.exp(2j * math.pi * frequency_hz * step_s)
    return complex(poly.polyval(z, num) / poly.polyval(z, den))


def quasi_polynomial(
    s: complex,
    params: LoopParams,
    delays_s: tuple[float, float],
    lambdas: tuple[float | None, float | None],
    regime: str = 'brake',
    speed_mps: float = 0.0,
) -> tuple[complex, complex]:
    """``(Delta(s), dDelta/ds)`` of the continuous-time loop (module notes)."""
    b, a = params.plant(regime, speed_mps)
    d, dd, nn, dn = [], [], [], []  # d_i, d_i', n_i, n_i' of both directions
    for tau, lam in zip(delays_s, lambdas, strict=True):
        ex = np.exp(-s * tau)
        if lam is None:
            terms = (1.0, 0.0, ex, -tau * ex)
        else:
            terms = (
                s + lam * ex,
                1.0 - lam * tau * ex,
                (s + lam) * ex,
                ex * (1.0 - tau * (s + lam)),
            )
        for store, term in zip((d, dd, nn, dn), terms, strict=True):
            store.append(term)
    p, dp = s * (s + a), 2.0 * s + a
    r = b * (params.kp_nm_per_mps * s + params.ki_nm_per_m)
    dr = b * params.kp_nm_per_mps
    value = p * d[0] * d[1] + r * nn[0] * nn[1]
    slope = (
        dp * d[0] * d[1]
        + p * (dd[0] * d[1] + d[0] * dd[1])
        + dr * nn[0] * nn[1]
        + r * (dn[0] * nn[1] + nn[0] * dn[1])
    )
    return complex(value), complex(slope)


def continuous_roots(
    seeds: np.ndarray,
    params: LoopParams,
    delays_s: tuple[float, float],
    lambdas: tuple[float | None, float | None],
    regime: str = 'brake',
    speed_mps: float = 0.0,
    tol: float = 1e-10,
) -> np.ndarray:
    """Roots of ``Delta(s)`` refined by Newton's method from ``seeds`` [1/s].

    Returns the distinct converged roots, rightmost first (seeds that do not converge
    within 60 iterations are dropped).
    """
    found: list[complex] = []
    for s0 in np.atleast_1d(seeds):
        s = complex(s0)
        for _ in range(60):
            value, slope = quasi_polynomial(s, params, delays_s, lambdas, regime, speed_mps)
            if slope == 0:
                break
            step = value / slope
            s -= step
            if abs(step) <= tol * max(1.0, abs(s)):
                if not any(abs(s - f) <= 1e-7 * max(1.0, abs(f)) for f in found):
                    found.append(s)
                break
    found.sort(key=lambda r: (-r.real, -r.imag))
    return np.array(found, dtype=complex)


@dataclass(frozen=True)
class RegimeResult:
    """Closed-loop spectrum of one linear regime.

    Attributes
    ----------
    regime : str
        ``drive`` or ``brake``.
    spectral_radius : float
        Largest ``|z|`` of the loop's roots [-]; stable iff < 1.
    rightmost_root : complex
        ``s = ln(z)/dt`` of that root [1/s] (positive imaginary part).
    stable : bool
        ``spectral_radius < 1``.
    continuous_root : complex
        Rightmost root of the quasi-polynomial ``Delta(s)`` found from the sampled loop's
        rightmost roots (:func:`continuous_roots`) [1/s]; nan (JSON: null) if none.
    """

    regime: str
    spectral_radius: float
    rightmost_root: complex
    stable: bool
    continuous_root: complex = complex(math.nan, math.nan)

    @property
    def frequency_hz(self) -> float:
        """Frequency of the rightmost root [Hz]."""
        return abs(self.rightmost_root.imag) / (2.0 * math.pi)

    @property
    def damping_ratio(self) -> float:
        """``-Re(s)/|s|`` of the rightmost root [-] (< 0: growing)."""
        s = self.rightmost_root
        return -s.real / abs(s) if abs(s) > 0 else 0.0

    def as_dict(self) -> dict[str, object]:
        """JSON-ready dictionary."""
        return {
            'regime': self.regime,
            'spectral_radius': self.spectral_radius,
            'rightmost_root': [self.rightmost_root.real, self.rightmost_root.imag],
            'frequency_hz': self.frequency_hz,
            'damping_ratio': self.damping_ratio,
            'stable': self.stable,
            'continuous_root': (
                None
                if math.isnan(self.continuous_root.real)
                else [self.continuous_root.real, self.continuous_root.imag]
            ),
        }


#: Rightmost roots of the sampled loop that seed the quasi-polynomial's roots [-].
_N_SEEDS = 6


def _regime_result(
    params: LoopParams,
    delays_s: tuple[float, float],
    lambdas: tuple[float | None, float | None],
    regime: str,
    speed_mps: float,
) -> RegimeResult:
    steps = (delay_steps(delays_s[0], params.step_s), delay_steps(delays_s[1], params.step_s))
    z = loop_roots(params, steps, lambdas, regime, speed_mps)
    rho = float(abs(z[0]))
    seeds = np.array([_to_s(x, params.step_s) for x in z[:_N_SEEDS] if x != 0])
    found = continuous_roots(seeds, params, delays_s, lambdas, regime, speed_mps)
    s_c = complex(found[0].real, abs(found[0].imag)) if found.size else complex(math.nan, math.nan)
    return RegimeResult(regime, rho, _to_s(z[0], params.step_s), rho < 1.0, s_c)


def _spectral_radius(
    params: LoopParams, steps: tuple[int, int], lam: float, regime: str, speed_mps: float
) -> float:
    z = poly.polyroots(characteristic_polynomial(params, steps, (lam, lam), regime, speed_mps))
    return float(np.max(np.abs(z)))


def _crossing_gains(
    params: LoopParams, steps: tuple[int, int], regime: str, speed_mps: float, lambda_top: float
) -> list[float]:
    """Gains in ``(0, lambda_top)`` at which a loop root crosses the unit circle."""
    b, a = params.plant(regime, speed_mps)
    dt = params.step_s
    kp, ki = params.kp_nm_per_mps, params.ki_nm_per_m
    d1, d2 = steps

    def coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = np.exp(1j * theta)
        p0 = w * w * (w - 1.0) * (w - 1.0 + a * dt)
        u1 = np.exp(1j * d1 * theta) * (w - 1.0)
        u2 = np.exp(1j * d2 * theta) * (w - 1.0)
        q = b * dt * (kp * (w - 1.0) + ki * dt)
        return (
            p0 * u1 * u2 + q * (w - 1.0) ** 2,
            p0 * (u1 + u2) + 2.0 * q * w * (w - 1.0),
            p0 + q * w * w,
        )

    def eliminated(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ca, cb, cc = coefficients(theta)
        ia, ib = np.conj(cc) * ca, np.conj(cc) * cb
        f = ia.real * ib.imag**2 - ia.imag * ib.imag * ib.real + ia.imag**2 * np.abs(cc) ** 2
        with np.errstate(divide='ignore', invalid='ignore'):
            mu = -ia.imag / ib.imag
        return f, mu, np.abs(ca) + np.abs(cb) + np.abs(cc)

    n_grid = max(20000, 64 * (d1 + d2 + 6))
    theta = math.pi * (np.arange(n_grid) + 0.5) / n_grid
    f, mu_grid, _ = eliminated(theta)
    # a crossing in range has a gain near (0, lambda_top) at both ends of its grid cell
    near = (mu_grid > -0.5 * lambda_top * dt) & (mu_grid < 1.5 * lambda_top * dt)
    cells = (np.sign(f[:-1]) * np.sign(f[1:]) < 0) & (near[:-1] | near[1:])
    gains: list[float] = []
    for i in np.flatnonzero(cells):
        th = brentq(
            lambda t: float(eliminated(np.array([t]))[0][0]), theta[i], theta[i + 1], xtol=1e-14
        )
        _, mu, scale = eliminated(np.array([th]))
        mu_star = float(mu[0])
        if not (math.isfinite(mu_star) and mu_star > 0.0):
            continue
        ca, cb, cc = coefficients(np.array([th]))
        residual = abs(ca[0] + mu_star * cb[0] + mu_star**2 * cc[0])
        if residual <= 1e-7 * (abs(ca[0]) + mu_star * abs(cb[0]) + mu_star**2 * abs(cc[0])):
            gains.append(mu_star / dt)
    # z = -1: every coefficient is real
    ca, cb, cc = (float(x[0].real) for x in coefficients(np.array([math.pi])))
    for mu_star in np.roots([cc, cb, ca]) if cc != 0 else np.roots([cb, ca]):
        if abs(mu_star.imag) < 1e-12 and mu_star.real > 0:
            gains.append(float(mu_star.real) / dt)
    return sorted(g for g in gains if 0.0 < g < lambda_top)


def _intersect(
    a: list[tuple[float, float]], b: list[tuple[float, float]]
) -> list[tuple[float, float]]:
    out = []
    for lo1, hi1 in a:
        for lo2, hi2 in b:
            lo, hi = max(lo1, lo2), min(hi1, hi2)
            if lo < hi:
                out.append((lo, hi))
    return sorted(out)


def stable_lambda_ranges(
    delay_12_s: float,
    delay_21_s: float,
    params: LoopParams | None = None,
    speed_mps: float = 0.0,
    regimes: tuple[str, ...] = REGIMES,
) -> tuple[tuple[float, float], ...]:
    """Open intervals of the gain ``lambda`` [1/s] (every observer) that keep the loop stable.

    Stable means: the loop is stable in every regime of ``regimes`` and the power
    signals' observers are stable (``lambda`` below :func:`error_system_limit` of both
    directions). Empty when no gain is stable.
    """
    p = LoopParams.from_sites() if params is None else params
    steps = (delay_steps(delay_12_s, p.step_s), delay_steps(delay_21_s, p.step_s))
    top = min(error_system_limit(delay_12_s, p.step_s), error_system_limit(delay_21_s, p.step_s))
    ranges = [(0.0, top)]
    for regime in regimes:
        cuts = [0.0, *_crossing_gains(p, steps, regime, speed_mps, top), top]
        stable = []
        for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
            if hi - lo <= 1e-12 * top:
                continue
            if _spectral_radius(p, steps, 0.5 * (lo + hi), regime, speed_mps) < 1.0:
                if stable and stable[-1][1] == lo:
                    stable[-1] = (stable[-1][0], hi)
                else:
                    stable.append((lo, hi))
        ranges = _intersect(ranges, stable)
    return tuple(ranges)


@dataclass(frozen=True)
class LoopReport:
    """Result of :func:`analyse_loop`.

    Attributes
    ----------
    delays_s : tuple[float, float]
        One-way delays ``(t_12, t_21)`` [s].
    steps : tuple[int, int]
        Delay steps ``(D_12, D_21)`` [-].
    step_s : float
        Engine step [s].
    lambda_per_s : float or None
        Gain of every observer [1/s]; ``None``: no compensation (hold).
    speed_mps : float
        Operating speed v_0 [m/s].
    regimes : tuple[RegimeResult, ...]
        Loop spectrum per regime.
    power_observer_limits : tuple[float, float]
        Largest stable gain of the power signals' observers per direction [1/s].
    power_observers_stable : bool
        Both power observers stable (always true for the hold).
    stable_ranges : tuple[tuple[float, float], ...]
        Gains keeping everything stable (:func:`stable_lambda_ranges`) [1/s].
    drive_ranges : tuple[tuple[float, float], ...]
        The same with the ``drive`` regime alone [1/s].
    """

    delays_s: tuple[float, float]
    steps: tuple[int, int]
    step_s: float
    lambda_per_s: float | None
    speed_mps: float
    regimes: tuple[RegimeResult, ...]
    power_observer_limits: tuple[float, float]
    power_observers_stable: bool
    stable_ranges: tuple[tuple[float, float], ...]
    drive_ranges: tuple[tuple[float, float], ...]

    @property
    def stable(self) -> bool:
        """Every regime and both power observers stable."""
        return self.power_observers_stable and all(r.stable for r in self.regimes)

    @property
    def worst(self) -> RegimeResult:
        """The regime with the largest spectral radius."""
        return max(self.regimes, key=lambda r: r.spectral_radius)

    @property
    def lambda_max(self) -> float:
        """Upper end of the stable range containing ``lambda`` (nan if none) [1/s]."""
        lam = self.lambda_per_s
        for lo, hi in self.stable_ranges:
            if lam is not None and lo < lam < hi:
                return hi
        return math.nan

    @property
    def margin(self) -> float:
        """Closed-loop gain margin ``lambda_max/lambda - 1`` [-] (nan if unstable or no gain)."""
        lam = self.lambda_per_s
        return self.lambda_max / lam - 1.0 if lam else math.nan

    def as_dict(self) -> dict[str, object]:
        """JSON-ready dictionary (complex numbers as ``[re, im]``, NaN as ``None``)."""

        def num(x: float) -> float | None:
            return None if math.isnan(x) else x

        return {
            'delays_s': list(self.delays_s),
            'delay_steps': list(self.steps),
            'step_s': self.step_s,
            'lambda': self.lambda_per_s,
            'speed_mps': self.speed_mps,
            'stable': self.stable,
            'regimes': [r.as_dict() for r in self.regimes],
            'worst_regime': self.worst.regime,
            'power_observer_lambda_max': list(self.power_observer_limits),
            'power_observers_stable': self.power_observers_stable,
            'stable_lambda_ranges': [list(r) for r in self.stable_ranges],
            'drive_only_lambda_ranges': [list(r) for r in self.drive_ranges],
            'lambda_max': num(self.lambda_max),
            'margin': num(self.margin),
        }


def analyse_loop(
    delay_12_s: float,
    delay_21_s: float,
    lambda_per_s: float | None,
    params: LoopParams | None = None,
    speed_mps: float = 0.0,
) -> LoopReport:
    """Closed-loop verdict for one pair of delays and one gain of every observer.

    Parameters
    ----------
    delay_12_s, delay_21_s : float
        One-way delays site 1 to site 2 (torque demand) and back (vehicle speed) [s].
    lambda_per_s : float or None
        Gain of every sliding observer [1/s], > 0; ``None`` for no compensation.
    params : LoopParams or None
        Loop data; ``None``: :meth:`LoopParams.from_sites` with the default presets.
    speed_mps : float
        Operating speed v_0 [m/s]; 0 (no drag damping) is the least damped.
    """
    p = LoopParams.from_sites() if params is None else params
    lam = _check_lambda(lambda_per_s)
    delays = (
        CHECKS.number(delay_12_s, 'delay_12', 's', 0.0, 60.0),
        CHECKS.number(delay_21_s, 'delay_21', 's', 0.0, 60.0),
    )
    steps = (delay_steps(delays[0], p.step_s), delay_steps(delays[1], p.step_s))
    limits = (error_system_limit(delays[0], p.step_s), error_system_limit(delays[1], p.step_s))
    regimes = tuple(_regime_result(p, delays, (lam, lam), r, speed_mps) for r in REGIMES)
    return LoopReport(
        delays_s=delays,
        steps=steps,
        step_s=p.step_s,
        lambda_per_s=lam,
        speed_mps=float(speed_mps),
        regimes=regimes,
        power_observer_limits=limits,
        power_observers_stable=lam is None or 0.0 < lam < min(limits),
        stable_ranges=stable_lambda_ranges(delays[0], delays[1], p, speed_mps),
        drive_ranges=stable_lambda_ranges(delays[0], delays[1], p, speed_mps, ('drive',)),
    )
