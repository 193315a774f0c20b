"""Stress control of a periodic cell: the servo that sets the strain rate of the stress-controlled
axes.

For a controlled axis ``a`` with target ``sigma*`` (compression positive) and error
``e = sigma* - sigma_aa`` the velocity gradient is (proportional-integral)

``L_aa = -(e + (1 / (4 tau_a)) int e dt) / (E_a tau_a)``,  ``tau_a = response * w_a / sqrt(E_a / rho)``,

clipped to ``+- rate_max``: ``E_a`` is the packing's stiffness against a strain of that axis from its
contacts (:func:`lsdem.engine.stress.cell_sums`), ``w_a`` the cell's width across it, ``rho``
the bulk density (grain mass over cell volume) and ``w_a / sqrt(E_a / rho)`` the transit time of
an elastic wave across the cell. With ``dsigma_aa / dt = -E_a L_aa`` the error obeys
``tau e'' + e' + e / (4 tau) = 0``: critically damped, settling in a few ``tau``, a loop a few
wave transits slow (``response`` of them), well behind the sample's own response, hence stable
whatever the contact stiffness. The integral removes the steady error that a proportional loop
keeps while the sample creeps or dilates under a strain-controlled axis; it accumulates only
near the target and while the rate is not capped (no wind-up). ``rate_max``
keeps the loading quasi-static: ``I_max sqrt(p* / rho_s) / d`` (inertial number ``I_max``, mean
target pressure ``p*``, grain density ``rho_s``, mean equivalent diameter ``d``). Far from the
target (an error above :data:`FAR` of it) or without contacts, the axis moves at ``rate_max``
towards it: there the contact network is forming or breaking up, and the stiffness of the few
contacts of a loose packing says nothing of the strain it needs.

Two guards keep the loop smooth where the packing is forming, and its stiffness jumps as contacts
open and close: the modulus used is the larger of the one measured now and its exponential mean
over :data:`SMOOTHING_STEPS` steps (over-estimating it only slows the loop), and the rate of an
axis changes by at most ``rate_max / RAMP_STEPS`` per step. Every change of ``L`` changes the
grains' velocities by ``dL (x - o)`` (:mod:`lsdem.engine.cell`), so an abrupt one would kick
the whole sample.

The servo says what it chose (:meth:`StressServo.describe`) and tracks whether it holds its
targets. An axis is *reached* when the exponential mean of its relative error over
:data:`APPROACH_TAUS` response times, from when it comes within :data:`FAR` of the target, falls
below ``tolerance`` (a transient that merely crosses the target does not count). After that the
exponential means of the signed relative error (the bias) and of its square (the fluctuation of a
small sample's stress) are kept over the hold time, :data:`HOLD_TAUS` response times or
``hold_window`` of strain at the fastest prescribed rate if that is longer; a bias beyond
``5 tolerance`` is reported (:meth:`StressServo.status`) and warned about once.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .cell import COMPONENTS, Servo

#: Mean relative error, in units of the tolerance, beyond which a reached target is "not held".
HOLD_FACTOR = 5.0
#: The per-axis state a checkpoint keeps and a new loading phase carries over.
STATE = ("reached", "hold_error", "error", "smoothed", "integral", "fluctuation", "approach")
#: Response times ``tau`` over which the servo's errors are averaged (at least).
HOLD_TAUS = 50.0
#: Response times over which the error is averaged to decide that a target is reached.
APPROACH_TAUS = 10.0
#: Relative error beyond which the axis moves at the capped rate.
FAR = 0.5
#: Steps of the exponential mean of the modulus.
SMOOTHING_STEPS = 50
#: Steps over which a controlled rate may go from 0 to ``rate_max``.
RAMP_STEPS = 100


class StressServo:
    """Drives the stress-controlled diagonal components of a cell's velocity gradient.

    Parameters
    ----------
    targets : mapping of str -> float
        ``{"xx": p, ...}`` (Pa, compression positive).
    options : Servo
    grain_diameter : float
        Mean equivalent-sphere diameter of the grains (m).
    grain_density : float
        Mean grain density (kg/m^3).
    """

    def __init__(self, targets: dict, options: Servo, grain_diameter: float, grain_density: float):
        self.targets = dict(targets)
        self.axes = [COMPONENTS[name][0] for name in self.targets]
        self.target = np.array([self.targets[name] for name in self.targets], dtype=np.float64)
        self.options = options
        p = float(self.target.mean()) if len(self.target) else 0.0
        self.rate_max = options.max_inertial_number * math.sqrt(p / grain_density) / grain_diameter if p > 0 else 0.0
        self.reached = np.zeros(len(self.axes), np.bool_)
        self.hold_error = np.zeros(len(self.axes))
        self.fluctuation = np.zeros(len(self.axes))
        self.approach = np.ones(len(self.axes))
        self.error = np.full(len(self.axes), np.inf)
        self.modulus = np.zeros(len(self.axes))
        self.smoothed = np.zeros(len(self.axes))
        self.integral = np.zeros(len(self.axes))
        self.tau = np.full(len(self.axes), np.inf)
        self._warned = False

    def describe(self) -> str:
        """The gains chosen, in words."""
        if not self.axes:
            return "no stress-controlled axis"
        names = ", ".join(f"{n} = {v:.4g} Pa" for n, v in self.targets.items())
        return (
            f"stress servo on {names}: proportional-integral, strain rate (sigma - target) / (E tau) with tau = "
            f"{self.options.response:g} elastic transits across the cell (E from the contacts), "
            f"capped at {self.rate_max:.3g} 1/s (inertial number {self.options.max_inertial_number:g})"
        )

    def update(self, L, sigma, modulus, rho_bulk: float, widths, dt: float, rate_reference: float) -> np.ndarray:
        """The velocity gradient for the next step (a copy of ``L`` with the controlled entries set).

        Parameters
        ----------
        L : ndarray, shape (3, 3)
        sigma : ndarray, shape (3, 3)
            Stress now (Pa, compression positive).
        modulus : ndarray, shape (3,)
            ``E_a`` (Pa).
        rho_bulk : float
            Grain mass over cell volume (kg/m^3).
        widths : ndarray, shape (3,)
            Cell widths (m).
        dt : float
            Time step (s), for the hold window.
        rate_reference : float
            Fastest prescribed strain rate (1/s), 0 when none: the hold time is at least
            ``hold_window / rate_reference``.
        """
        out = np.array(L, dtype=np.float64)
        finite = self.tau[np.isfinite(self.tau)]
        hold = HOLD_TAUS * float(finite.max()) if len(finite) else self.options.hold_window / max(self.rate_max, 1e-300)
        if rate_reference:
            hold = max(hold, self.options.hold_window / abs(rate_reference))
        w = min(1.0, dt / hold)
        for k, a in enumerate(self.axes):
            target = self.target[k]
            diff = target - float(sigma[a, a])
            self.smoothed[k] += (float(modulus[a]) - self.smoothed[k]) / SMOOTHING_STEPS
            E = max(float(modulus[a]), self.smoothed[k])
            self.modulus[k] = E
            if E > 0 and rho_bulk > 0 and abs(diff) < FAR * target:
                tau = self.options.response * float(widths[a]) / math.sqrt(E / rho_bulk)
                self.tau[k] = tau
                rate = -(diff + self.integral[k] / (4.0 * tau)) / (E * tau)
                if abs(rate) < self.rate_max:
                    self.integral[k] += diff * dt
            else:
                self.tau[k] = np.inf
                rate = -math.copysign(self.rate_max, diff)
            rate = min(max(rate, -self.rate_max), self.rate_max)
            step = self.rate_max / RAMP_STEPS
            out[a, a] = min(max(rate, L[a, a] - step), L[a, a] + step)
            err = diff / target
            self.error[k] = abs(err)
            if not self.reached[k]:
                if abs(err) < FAR and self.approach[k] >= FAR:
                    self.approach[k] = abs(err)  # entering the linear range: start the mean
                settle = min(1.0, dt / (APPROACH_TAUS * self.tau[k])) if np.isfinite(self.tau[k]) else 0.0
                self.approach[k] += settle * (abs(err) - self.approach[k])
                if self.approach[k] < self.options.tolerance:
                    self.reached[k] = True
                    self.hold_error[k] = err
                    self.fluctuation[k] = err * err
            else:
                self.hold_error[k] += w * (err - self.hold_error[k])
                self.fluctuation[k] += w * (err * err - self.fluctuation[k])
        bias = np.abs(self.hold_error)
        if not self._warned and np.any(self.reached & (bias > HOLD_FACTOR * self.options.tolerance)):
            self._warned = True
            k = int(np.argmax(np.where(self.reached, bias, -1)))
            name = list(self.targets)[k]
            warnings.warn(
                f"the stress servo cannot hold sigma_{name} = {self.target[k]:.4g} Pa: it stays "
                f"{100 * abs(self.hold_error[k]):.1f}% {'below' if self.hold_error[k] > 0 else 'above'} it on average over {hold:.3g} s "
                f"(tolerance {100 * self.options.tolerance:g}%); load more slowly or raise cell.servo.response",
                RuntimeWarning,
                stacklevel=4,
            )
        return out

    def status(self) -> dict:
        """Per controlled component: target, relative error now, reached, mean signed relative
        error (``bias``, positive below the target) and rms relative error since, held, modulus and
        response time."""
        return {
            name: {
                "target": float(self.target[k]),
                "error": float(self.error[k]),
                "reached": bool(self.reached[k]),
                "bias": float(self.hold_error[k]),
                "rms": float(math.sqrt(self.fluctuation[k])),
                "held": bool(self.reached[k] and abs(self.hold_error[k]) <= HOLD_FACTOR * self.options.tolerance),
                "modulus": float(self.modulus[k]),
                "tau": float(self.tau[k]),
            }
            for k, name in enumerate(self.targets)
        }

    def carry_from(self, other: StressServo) -> None:
        """Keep the state of ``other`` for the components whose target is unchanged (a new
        loading phase that holds the same confinement)."""
        old = {name: k for k, name in enumerate(other.targets)}
        for k, name in enumerate(self.targets):
            j = old.get(name)
            if j is None or other.target[j] != self.target[k]:
                continue
            for a in STATE:
                getattr(self, a)[k] = getattr(other, a)[j]

    def to_arrays(self) -> dict:
        """The per-axis state (:data:`STATE`), for a checkpoint."""
        return {a: getattr(self, a).copy() for a in STATE}

    def from_arrays(self, data: dict) -> None:
        """Continue from :meth:`to_arrays` of a servo on the same axes."""
        if len(data["reached"]) == len(self.reached):
            for a in STATE:
                getattr(self, a)[:] = data[a]
