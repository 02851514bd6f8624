# SPDX-License-Identifier: Apache-2.0
"""Site-1 safe state while the link to site 2 is down.

When the incoming coupling stream falls silent (:class:`fcev_common.link_health.LinkMonitor`),
site 1 can no longer close the speed loop: the vehicle speed it holds is stale. It
therefore

* ramps the torque demand it sends linearly from its value at the outage to zero over
  ``ramp_s`` (the driver's integrator is frozen meanwhile, so it resumes without
  wind-up);
* ramps the DC-bus load it serves — the power request held from the last sample — to
  zero over the same time, as the motors it stands for stop drawing;
* commands the fuel cell to idle (``min_power_w``) through its rate limit.

The step itself is :func:`fcev_site1.site.site1_safe_step`. No ROS import.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ['SafeState1']


@dataclass
class SafeState1:
    """Ramp of the torque demand and bus load of site 1 to zero.

    Parameters
    ----------
    ramp_ns : int
        Time from the held values to zero [ns], > 0.

    Attributes
    ----------
    active : bool
        The site is in the safe state.
    """

    ramp_ns: int
    active: bool = False
    entered_ns: int = -1
    torque_nm: float = 0.0
    load_w: float = 0.0
    next_ramp_ns: int = 0

    def __post_init__(self) -> None:
        if self.ramp_ns <= 0:
            raise ValueError(f'parameter safe_state.ramp_s = {self.ramp_ns * 1e-9:g}: must be > 0')
        self.next_ramp_ns = self.ramp_ns

    def set_ramp(self, ramp_ns: int) -> None:
        """Ramp time [ns], > 0, from the next entry on (a ramp in progress keeps its own,
        so the values it sends never jump)."""
        if ramp_ns <= 0:
            raise ValueError(f'parameter safe_state.ramp_s = {ramp_ns * 1e-9:g}: must be > 0')
        self.next_ramp_ns = ramp_ns
        if not self.active:
            self.ramp_ns = ramp_ns

    def enter(self, t_ns: int, torque_nm: float, load_w: float) -> None:
        """Enter at step time ``t_ns`` from the last torque demand [N*m] and bus load [W]."""
        self.ramp_ns = self.next_ramp_ns
        self.active = True
        self.entered_ns = t_ns
        self.torque_nm = torque_nm
        self.load_w = load_w

    def leave(self) -> None:
        self.active = False

    def factor(self, t_ns: int) -> float:
        """Share of the held values still applied at ``t_ns`` [-], 1 down to 0."""
        return max(0.0, 1.0 - (t_ns - self.entered_ns) / self.ramp_ns)

    def values(self, t_ns: int) -> tuple[float, float]:
        """Torque demand [N*m] and bus load [W] at step time ``t_ns``."""
        f = self.factor(t_ns)
        return f * self.torque_nm, f * self.load_w
