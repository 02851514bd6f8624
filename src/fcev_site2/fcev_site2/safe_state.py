# SPDX-License-Identifier: Apache-2.0
"""Site-2 safe state while the link to site 1 is down: brake to a stop.

When the incoming coupling stream falls silent, the torque demand site 2 holds is
stale. It brakes the vehicle instead, with the torque demand that gives the
deceleration ``a_safe`` from the brakes alone (road loads add to it):

.. math:: T_{safe} = -\\frac{m \\delta\\, a_{safe}\\, r\\, \\eta_t}{i}

because a negative demand ``T`` brakes with ``-T i / (\\eta_t r)`` at the wheels,
regeneration and friction brakes together (:func:`fcev_site2.site.site2_step`). At
standstill the same demand holds the car (the speed does not go negative). No ROS
import.
"""

from __future__ import annotations

__all__ = ['safe_torque_demand']


def safe_torque_demand(kernel, deceleration_m_s2: float) -> float:
    """Torque demand that brakes the vehicle at ``deceleration_m_s2`` [N*m], <= 0.

    Parameters
    ----------
    kernel : Site2Kernel
        Kernel parameters (:meth:`fcev_site2.params.Site2Params.kernel`).
    deceleration_m_s2 : float
        Deceleration from the brakes [m/s^2], > 0.
    """
    if not deceleration_m_s2 > 0.0:
        raise ValueError(
            f'parameter safe_state.deceleration_mps2 = {deceleration_m_s2}: must be > 0'
        )
    m_eff = kernel.mass_kg * kernel.rotational_mass_factor
    return (
        -m_eff
        * deceleration_m_s2
        * kernel.tyre_radius_m
        * kernel.transmission_efficiency
        / kernel.transmission_ratio
    )
