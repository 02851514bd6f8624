# SPDX-License-Identifier: Apache-2.0
"""The delayed closed loop, linearised: driver PI, vehicle, both links and the observers.

In the coupled test the observers sit inside a loop: the driver's PI at site 1 turns the
estimated speed into a torque demand, the link carries it to site 2 (delay ``t_12``), its
observer gives the motors their torque, the vehicle answers with a speed, and the link
back (delay ``t_21``) and the speed observer close the loop. This module models that
loop, linearised, exactly as the offline engine steps it (:class:`LinearLoop`), and in
continuous time; :mod:`fcev_observer.loop_stability` judges it.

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

Its roots are the non-zero eigenvalues of the loop's step map
(:meth:`LinearLoop.matrix`), so the sampled loop is stable iff they all lie inside the
unit circle. This is the exact criterion of the linearised engine; ``s = ln(z)/dt`` [1/s]
(:func:`s_plane`) maps a root to the ``s`` plane. The power signals (power request to
site 1, source power to site 2) do not feed back into the loop (site 2 does not limit its
motors by the source power; the ECU's SOC correction is local and undelayed): their
observers add their error systems
``z^{D+1} - z^D + mu = 0``, stable iff ``0 < lambda < (2/dt) sin(pi/(2(2D + 1)))``
(:func:`error_system_limit`), which tends to ``pi/(2 t_d)`` as ``dt -> 0``.

In continuous time (``dt -> 0``, delays ``tau_i``) the same loop has the characteristic
quasi-polynomial (:meth:`LinearLoop.quasi_polynomial`)

    Delta(s) = s (s + a) d_1(s) d_2(s) + b (K_p s + K_i) n_1(s) n_2(s),
    d_i = s + lambda_i e^{-s tau_i},   n_i = (s + lambda_i) e^{-s tau_i}

(hold: ``d_i = 1``, ``n_i = e^{-s tau_i}``), retarded (the highest power ``s^4`` carries
no delay); :meth:`LinearLoop.continuous_roots` refines its rightmost roots by Newton's
method from the discrete ones. Removing the loop (``K_p = K_i = 0``) leaves the error systems
``s + lambda e^{-s tau} = 0`` of :mod:`fcev_observer.stability`.

References
----------
Michiels, W. and Niculescu, S.-I., *Stability and Stabilization of Time-Delay Systems*,
SIAM, 2007, ch. 1-2 (spectrum of retarded systems).
Breda, D., Maset, S. and Vermiglio, R., *Stability of Linear Delay Differential
Equations*, Springer, 2015 (discretisation of the delay operator: the sampled loop's
step map is such a discretisation, exact for the engine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as poly

from fcev_site1.site import Site1Params
from fcev_site2.params import Site2Params
from fcev_site2.vehicle import drive_force

from .errors import CHECKS, ParameterError

__all__ = [
    'REGIMES',
    'LinearLoop',
    'LoopParams',
    'check_loop_lambda',
    'delay_steps',
    'error_system_limit',
    'observer_response',
    's_plane',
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


def check_loop_lambda(lam: float | None, name: str = 'lambda') -> float | None:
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


@dataclass(frozen=True)
class LinearLoop:
    """The loop linearised in one regime at one operating speed, with its observer gains.

    The delays are given per question: in steps ``(D_12, D_21)`` [-] for the sampled
    loop (:meth:`polynomial`, :meth:`matrix`, :meth:`roots`), in seconds ``(t_12, t_21)``
    for the continuous one (:meth:`quasi_polynomial`, :meth:`continuous_roots`).

    Attributes
    ----------
    params : LoopParams
        Loop data.
    lambdas : tuple
        Observer gains ``(lambda_12, lambda_21)`` of torque demand and vehicle speed
        [1/s]; ``None`` for the hold.
    regime : str
        ``drive`` or ``brake`` (:data:`REGIMES`).
    speed_mps : float
        Operating speed v_0 [m/s].
    """

    params: LoopParams
    lambdas: tuple[float | None, float | None]
    regime: str = 'brake'
    speed_mps: float = 0.0

    def polynomial(self, steps: tuple[int, int]) -> np.ndarray:
        """Coefficients of ``chi(z)`` (module notes), ascending powers ``z^0 .. z^n``, with
        the delay steps ``steps = (D_12, D_21)`` [-] of torque demand and vehicle speed."""
        params = self.params
        b, a = params.plant(self.regime, self.speed_mps)
        dt = params.step_s
        n1, e1 = _observer_polys(steps[0], check_loop_lambda(self.lambdas[0], 'lambda_12'), dt)
        n2, e2 = _observer_polys(steps[1], check_loop_lambda(self.lambdas[1], 'lambda_21'), dt)
        loop_den = poly.polymul([-1.0, 1.0], [a * dt - 1.0, 1.0])
        driver = np.array([params.ki_nm_per_m * dt - params.kp_nm_per_mps, params.kp_nm_per_mps])
        return poly.polyadd(
            poly.polymul(poly.polymul(loop_den, e1), e2),
            b * dt * poly.polymul(poly.polymul(driver, n1), n2),
        )

    def matrix(self, steps: tuple[int, int]) -> np.ndarray:
        """Step map ``x_{k+1} = M x_k`` of the linearised engine loop (delay steps ``steps``).

        State: driver integral ``z_k`` [m], speed ``v_k`` [m/s], per direction the samples
        sent ``x_{k-1} .. x_{k-1-D}`` and (sliding observer) the estimates
        ``x_hat_k .. x_hat_{k-D}``, torque demand first, then speed. The order of the
        operations is the engine's (:mod:`fcev_bringup.engine`): both sites step with the
        estimates for ``t_k``, then the observers take the samples that arrived by ``t_k``
        and estimate ``t_{k+1}``.
        """
        params = self.params
        b, a = params.plant(self.regime, self.speed_mps)
        dt = params.step_s
        lam = (
            check_loop_lambda(self.lambdas[0], 'lambda_12'),
            check_loop_lambda(self.lambdas[1], 'lambda_21'),
        )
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

    def roots(self, steps: tuple[int, int]) -> np.ndarray:
        """Roots of ``chi(z)``, largest modulus first (conjugate pairs: positive imaginary
        first)."""
        z = poly.polyroots(self.polynomial(steps))
        order = np.lexsort((-z.imag, -np.round(np.abs(z), 12)))
        return z[order]

    def quasi_polynomial(
        self, s: complex, delays_s: tuple[float, float]
    ) -> tuple[complex, complex]:
        """``(Delta(s), dDelta/ds)`` of the continuous-time loop with the delays ``delays_s``
        [s] (module notes)."""
        params = self.params
        b, a = params.plant(self.regime, self.speed_mps)
        d, dd, nn, dn = [], [], [], []  # d_i, d_i', n_i, n_i' of both directions
        for tau, lam in zip(delays_s, self.lambdas, strict=True):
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
        self, seeds: np.ndarray, delays_s: tuple[float, float], tol: float = 1e-10
    ) -> np.ndarray:
        """Roots of ``Delta(s)`` refined by Newton's method from ``seeds`` [1/s].

        Returns the distinct converged roots, rightmost first (seeds that do not converge
        within 60 iterations are dropped).
        """
        found: list[complex] = []
        for s0 in np.atleast_1d(seeds):
            s = complex(s0)
            for _ in range(60):
                value, slope = self.quasi_polynomial(s, delays_s)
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


def s_plane(z: complex, dt: float) -> complex:
    """``s = ln(z)/dt`` [1/s] of a root ``z`` of the sampled loop (``z = 0``: ``-inf``)."""
    return complex(np.log(complex(z))) / dt if z != 0 else complex(-math.inf, 0.0)


def observer_response(lam: float | None, steps: int, step_s: float, frequency_hz: float) -> complex:
    """``G(e^{j omega dt})`` of one sampled observer at ``frequency_hz`` [Hz] (module notes)."""
    num, den = _observer_polys(steps, check_loop_lambda(lam), step_s)
    z = np.exp(2j * math.pi * frequency_hz * step_s)
    return complex(poly.polyval(z, num) / poly.polyval(z, den))
