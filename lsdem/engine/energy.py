"""Energy ledger of a simulation.

Stored energies are evaluated from the state and the contacts: translational and rotational
kinetic energy, gravitational potential ``-m g . x``, the elastic energy of the normal law and of
the tangential springs. Dissipation and external work are rates integrated over time by the
trapezoidal rule at the step points: normal damping ``-(f_n - f_e) u_n``, rolling resistance, and
the work of the wall velocities on the grains, and in a periodic cell the work of the cell
(the power ``f . L h n`` of the contacts across its boundary, and the kinetic energy given to the
grains when its velocity gradient changes or when a grain is replaced by its image, :mod:`lsdem.engine.cell`). Friction is obtained from the work of all
tangential forces on the relative tangential motion minus the change of the spring energy
(whatever the springs did not store was dissipated). The balance

    E(t) + D_damping + D_friction + D_rolling - W_walls - W_cell - E(0)

is zero for an exact integration; its size relative to the energy scale of the run measures the
time-integration error and is reported with every run.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class EnergyReport:
    """Energy terms at one instant (J).

    Attributes
    ----------
    kinetic, rotational, gravitational, elastic_normal, elastic_tangential : float
        Stored energies.
    dissipated_damping, dissipated_friction, dissipated_rolling : float
        Cumulative dissipation since t = 0.
    work_walls : float
        Cumulative work of moving walls on the grains.
    balance_error : float
        Total minus initial energy, dissipation included, minus wall and cell work.
    relative_error : float
        ``balance_error`` over the largest energy magnitude seen in the ledger.
    """

    kinetic: float
    rotational: float
    gravitational: float
    elastic_normal: float
    elastic_tangential: float
    dissipated_damping: float
    dissipated_friction: float
    dissipated_rolling: float
    work_walls: float
    balance_error: float
    relative_error: float
    work_cell: float = 0.0

    @property
    def total(self) -> float:
        """Mechanical energy (stored terms)."""
        return self.kinetic + self.rotational + self.gravitational + self.elastic_normal + self.elastic_tangential

    def as_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        return (
            f"E = {self.total:.6g} J (kinetic {self.kinetic:.4g}, rotational {self.rotational:.4g}, "
            f"gravity {self.gravitational:.4g}, elastic {self.elastic_normal + self.elastic_tangential:.4g}); "
            f"dissipated {self.dissipated_damping + self.dissipated_friction + self.dissipated_rolling:.4g}; "
            f"wall work {self.work_walls:.4g}; balance error {self.balance_error:.3g} J "
            f"({self.relative_error:.2e} relative)"
        )


def kinetic_energy(mass, velocity) -> float:
    """Translational kinetic energy ``sum m v^2 / 2``."""
    return float(0.5 * np.sum(mass * np.einsum("na,na->n", velocity, velocity)))


def rotational_energy(angular_momentum, inertia) -> float:
    """Rotational kinetic energy ``sum L_k^2 / (2 I_k)`` (body frame)."""
    return float(0.5 * np.sum(angular_momentum**2 / inertia))


def gravitational_energy(mass, position, gravity) -> float:
    """``-sum m g . x`` (zero at the origin)."""
    return float(-np.sum(mass * (position @ np.asarray(gravity, dtype=np.float64))))


class EnergyLedger:
    """Accumulates dissipation and wall work by the trapezoidal rule.

    ``rates`` passed to :meth:`advance` are (damping power, tangential work rate, rolling power,
    wall power, cell power) at the end of a step; the tangential work rate is ``f_t . u_t``
    (negative when friction dissipates). Work given at once (the cell's change of velocity
    gradient) is added to :attr:`cell` directly.
    """

    def __init__(self):
        self.damping = 0.0
        self.tangential_work = 0.0
        self.rolling = 0.0
        self.walls = 0.0
        self.cell = 0.0
        self.previous = np.zeros(5)
        self.initial = None
        self.scale = 0.0

    def start(self, rates, stored: float, scale: float):
        self.previous = np.zeros(5)
        self.previous[: len(rates)] = rates
        self.initial = float(stored)
        self.scale = float(scale)

    def advance(self, rates, dt: float):
        now = np.zeros(5)
        now[: len(rates)] = rates
        inc = 0.5 * dt * (self.previous + now)
        self.damping += inc[0]
        self.tangential_work += inc[1]
        self.rolling += inc[2]
        self.walls += inc[3]
        self.cell += inc[4]
        self.previous = now

    def report(self, kinetic, rotational, gravitational, elastic_normal, elastic_tangential) -> EnergyReport:
        stored = kinetic + rotational + gravitational + elastic_normal + elastic_tangential
        friction = -self.tangential_work - elastic_tangential
        balance = stored + self.damping + friction + self.rolling - self.walls - self.cell - self.initial
        self.scale = max(
            self.scale,
            abs(kinetic) + abs(rotational) + abs(elastic_normal),
            abs(self.walls),
            abs(self.cell),
            abs(stored - self.initial),
        )
        rel = abs(balance) / self.scale if self.scale > 0 else 0.0
        return EnergyReport(
            kinetic,
            rotational,
            gravitational,
            elastic_normal,
            elastic_tangential,
            self.damping,
            friction,
            self.rolling,
            self.walls,
            balance,
            rel,
            self.cell,
        )

    def to_array(self) -> np.ndarray:
        return np.concatenate(
            [
                [self.damping, self.tangential_work, self.rolling, self.walls, self.initial, self.scale],
                self.previous[:4],
                [self.cell, self.previous[4]],
            ]
        )

    @classmethod
    def from_array(cls, a) -> EnergyLedger:
        led = cls()
        led.damping, led.tangential_work, led.rolling, led.walls, led.initial, led.scale = (float(x) for x in a[:6])
        led.previous[:4] = a[6:10]
        if len(a) >= 12:  # with the work of a periodic cell
            led.cell, led.previous[4] = float(a[10]), float(a[11])
        return led
