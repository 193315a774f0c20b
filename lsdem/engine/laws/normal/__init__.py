"""Normal contact laws as entries: one module per law, found here and registered by name.

A law is a :class:`NormalLaw`: its elastic force function (a jitted function of one contact,
``force(delta, k) -> (force, stiffness, energy)`` on a penetration depth ``delta > 0``), whether
it acts per contact patch (on the depth of the deepest node) or per node (every penetrating
node adds its own force with stiffness ``k * node area``), the rule that gives the contact
stiffness ``dF/d(delta)`` for the time step (:mod:`lsdem.engine.timestep`), the units of its
stiffness ``kn`` and the rule that mixes the ``kn`` of two materials.

Adding a law is one module in this package that defines ``LAW = NormalLaw(...)`` (or a call of
:func:`register` from anywhere, before the simulation is built); :func:`normal_law` raises
:class:`lsdem.SceneError` for a name that is not registered, so an unknown law never falls into
another law's branch. The contact loop reaches the laws through :func:`dispatcher`, a chain of
jitted tests of the law code built from the registry; the loop is compiled (and cached) once per
set of registered laws (:func:`registry_key`).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import inspect
import math
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass

import numba as nb

from ....errors import SceneError


def harmonic_mean(a: float, b: float) -> float:
    """Stiffness of two materials in series, ``2 a b / (a + b)`` (the default mixing rule)."""
    return 2.0 * a * b / (a + b)


@dataclass(frozen=True)
class StiffnessInput:
    """What a law's time-step stiffness rule may use (one material pair, its lightest particles).

    Attributes
    ----------
    kn : float
        The pair's stiffness parameter, in the law's units.
    energy : float
        Kinetic energy of the reference impact, ``m* v^2 / 2`` (J).
    load : float
        Static load on the contact, the weight of a column of grains (N).
    cap : float
        Largest reference overlap (m).
    radius : float
        Smallest bounding radius of the pair (m).
    overlap, area : ndarray, shape (H,), optional
        For a per-node law: overlaps (m, increasing) and the node area that penetrates at each
        (m^2; both surfaces, weighted as in the contact loop). None for per-patch laws.
    min_node_area : float
        Smallest node area of the library (m^2).
    """

    kn: float
    energy: float
    load: float
    cap: float
    radius: float
    overlap: object = None
    area: object = None
    min_node_area: float = 0.0


@dataclass(frozen=True)
class NormalLaw:
    """One normal contact law.

    Attributes
    ----------
    name : str
        What scenes call it (``Material.normal_law``).
    force : numba dispatcher
        ``force(delta, k) -> (force, stiffness, energy)``: elastic force magnitude (N) on a depth
        ``delta > 0`` (m), its derivative and the stored energy (J). Jitted with
        ``inline="always"``.
    per_node : bool
        True: applied at every penetrating node with ``k = s kn a |grad phi|``-weighted
        stiffness (``a`` the node area, ``s`` = 1/2 between particles); False: once per patch on
        the depth of its deepest node.
    reference_stiffness : callable
        ``reference_stiffness(StiffnessInput) -> float``: the contact stiffness ``dF/d(delta)``
        (N/m) that sets the collision time of eq. 6 for the time step.
    stiffness_units : str
        Units of ``kn`` (e.g. ``"N/m"``).
    mix : callable
        ``mix(kn_a, kn_b) -> kn`` of a pair of materials (default :func:`harmonic_mean`).
    description : str
    """

    name: str
    force: object
    per_node: bool
    reference_stiffness: Callable
    stiffness_units: str
    mix: Callable = harmonic_mean
    description: str = ""


_REGISTRY: dict[str, NormalLaw] = {}
_DISPATCH: dict[str, object] = {}
_KEY: list = []  # the digest of the registry as it is now, computed once per change


def register(law: NormalLaw) -> NormalLaw:
    """Add ``law`` to the registry (replacing nothing: a name is registered once)."""
    if not isinstance(law, NormalLaw):
        raise SceneError(f"register: expected a NormalLaw; got {type(law).__name__}")
    if law.name in _REGISTRY and _REGISTRY[law.name] is not law:
        raise SceneError(f"normal law {law.name!r} is already registered")
    _REGISTRY[law.name] = law
    _KEY.clear()
    return law


@contextlib.contextmanager
def registered(law: NormalLaw):
    """Register ``law`` for the duration of a ``with`` block (e.g. a test of a new law)."""
    register(law)
    try:
        yield law
    finally:
        _REGISTRY.pop(law.name, None)
        _KEY.clear()


def normal_laws() -> dict[str, NormalLaw]:
    """The registered laws by name, in code order."""
    return dict(_REGISTRY)


def normal_law(name: str, where: str = "normal_law") -> NormalLaw:
    """The registered law called ``name``; :class:`lsdem.SceneError` naming ``where`` otherwise."""
    law = _REGISTRY.get(name)
    if law is None:
        raise SceneError(f"{where} must be one of {sorted(_REGISTRY)}; got {name!r}")
    return law


def sphere_pair_contact(law: NormalLaw, delta: float, kn: float, radius: float) -> tuple[float, float]:
    """Elastic force (N) and stored energy (J) of two spheres of radius ``radius`` (m) that
    overlap by ``delta`` (m) under ``law`` with stiffness ``kn`` (the law's units).

    A per-patch law acts on the depth itself: ``force(delta, kn)``. A per-node law acts on every
    element of the overlap; over the gap ``T(y) = delta - |y|^2 / radius`` between the spheres
    the area where the gap lies between ``T`` and ``T + dT`` is ``pi radius dT``, so the force is
    ``pi radius u(delta)`` and the energy ``pi radius`` times the integral of ``u`` (``u`` the
    law's energy per unit area: ``kn pi radius delta^2 / 2`` for the volumetric law, kn times
    the lens's volume to first order), as in the refined contact's model.
    """
    force, _, energy = law.force(float(delta), float(kn))
    if not law.per_node:
        return float(force), float(energy)
    from scipy.integrate import quad

    work, _ = quad(lambda t: law.force(t, float(kn))[2], 0.0, float(delta))
    return float(math.pi * radius * energy), float(math.pi * radius * work)


def law_code(name: str) -> int:
    """Code of a registered law in the material-pair table and in :func:`dispatcher`."""
    normal_law(name)
    return list(_REGISTRY).index(name)


def registry_key() -> str:
    """Digest of the registered laws (names, order and the source of their force functions)."""
    if _KEY:
        return _KEY[0]
    h = hashlib.sha256()
    for name, law in _REGISTRY.items():
        h.update(name.encode())
        try:
            h.update(inspect.getsource(law.force.py_func).encode())
        except (OSError, TypeError, AttributeError):
            h.update(repr(law.force).encode())
    _KEY.append(h.hexdigest()[:12])
    return _KEY[0]


@nb.njit(inline="always")
def _unknown(delta, k, code):
    return math.nan, math.nan, math.nan


def _link(code, force, rest):
    @nb.njit(inline="always")
    def dispatch(delta, k, c):
        if c == code:
            return force(delta, k)
        return rest(delta, k, c)

    return dispatch


def dispatcher():
    """``normal_force(delta, k, code) -> (force, stiffness, energy)`` over the registered laws.

    NaN for a code that is not registered (the pair table holds only registered ones).
    """
    key = registry_key()
    if key not in _DISPATCH:
        chain = _unknown
        for code, law in reversed(list(enumerate(_REGISTRY.values()))):
            chain = _link(code, law.force, chain)
        _DISPATCH[key] = chain
    return _DISPATCH[key]


def _discover():
    """Register the law of every module of this package (``LAW``), in a fixed order."""
    order = {"linear": 0, "hertz": 1, "volumetric": 2}
    names = sorted((m.name for m in pkgutil.iter_modules(__path__)), key=lambda n: (order.get(n, 99), n))
    for name in names:
        module = importlib.import_module(f"{__name__}.{name}")
        law = getattr(module, "LAW", None)
        if isinstance(law, NormalLaw):
            register(law)


_discover()
