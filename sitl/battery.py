"""A simple battery model for BATTERY_STATUS and SYS_STATUS.

Open-circuit cell voltage linear in the state of charge, a series resistance, and a current that grows as
thrust^1.5 (momentum theory: rotor power ~ T^1.5):

    I = I_hover (T / T_hover)^1.5 + I_avionics   (armed),   I = I_avionics   (disarmed)
    V = n_cells (V_empty + (V_full - V_empty) soc) - I R
    consumed_mAh += I dt / 3.6,   soc = 1 - consumed_mAh / capacity_mAh   (>= 0)
"""

from __future__ import annotations

__all__ = ["Battery", "CHARGE_STATE_OK", "CHARGE_STATE_LOW", "CHARGE_STATE_CRITICAL", "CHARGE_STATE_EMERGENCY"]

CHARGE_STATE_OK = 1        # MAV_BATTERY_CHARGE_STATE_OK
CHARGE_STATE_LOW = 2       # MAV_BATTERY_CHARGE_STATE_LOW
CHARGE_STATE_CRITICAL = 3  # MAV_BATTERY_CHARGE_STATE_CRITICAL
CHARGE_STATE_EMERGENCY = 4  # MAV_BATTERY_CHARGE_STATE_EMERGENCY


class Battery:
    """State of one battery pack; :meth:`step` integrates it over dt.

    Parameters
    ----------
    cfg : BatteryConfig (flightctl.config)
        cells, capacity_mah, full_cell_v, empty_cell_v, internal_resistance_ohm, hover_current_a,
        avionics_current_a, low_pct, critical_pct.
    """

    def __init__(self, cfg) -> None:
        self.cfg = cfg
        self.consumed_mah = 0.0
        self.energy_j = 0.0
        self.current_a = float(cfg.avionics_current_a)
        self.soc = 1.0
        self.voltage_v = self._voltage(self.current_a)

    def _voltage(self, current_a: float) -> float:
        c = self.cfg
        ocv = c.empty_cell_v + (c.full_cell_v - c.empty_cell_v) * self.soc
        return max(c.cells * ocv - current_a * c.internal_resistance_ohm, 0.0)

    def step(self, thrust_n: float, hover_thrust_n: float, armed: bool, dt_s: float) -> None:
        """Integrate over ``dt_s``.

        Parameters
        ----------
        thrust_n : float
            Total rotor thrust applied over the step [N].
        hover_thrust_n : float
            Thrust at hover, m g [N].
        armed : bool
            Motors armed (else only the avionics draw current).
        dt_s : float
            Step [s].
        """
        c = self.cfg
        i = c.avionics_current_a
        if armed and hover_thrust_n > 0.0:
            i += c.hover_current_a * (max(thrust_n, 0.0) / hover_thrust_n) ** 1.5
        self.current_a = i
        self.consumed_mah += i * dt_s / 3.6
        self.soc = max(0.0, 1.0 - self.consumed_mah / c.capacity_mah)
        self.voltage_v = self._voltage(i)
        self.energy_j += self.voltage_v * i * dt_s

    @property
    def remaining_pct(self) -> float:
        """Remaining charge [%]."""
        return 100.0 * self.soc

    @property
    def time_remaining_s(self) -> float:
        """Remaining time at the present current [s]."""
        if self.current_a <= 0.0:
            return 0.0
        return self.soc * self.cfg.capacity_mah * 3.6 / self.current_a

    @property
    def charge_state(self) -> int:
        """MAV_BATTERY_CHARGE_STATE: OK, LOW (below low_pct), CRITICAL (below critical_pct), EMERGENCY (empty)."""
        pct = self.remaining_pct
        if pct <= 0.0:
            return CHARGE_STATE_EMERGENCY
        if pct < self.cfg.critical_pct:
            return CHARGE_STATE_CRITICAL
        if pct < self.cfg.low_pct:
            return CHARGE_STATE_LOW
        return CHARGE_STATE_OK
