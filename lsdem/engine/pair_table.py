"""The material-pair table: contact-law parameters of every pair of materials, built once.

Columns are named once, here (:data:`COLUMNS`), each with its units and its mixing rule; the
contact loop reads them through the index constants below, everything else by name
(:meth:`PairTable.column`). A value comes from the scene's ``[[material_pairs]]`` override where
one sets it, otherwise from the two materials by the column's mixing rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from .laws import DAMPING_TREATMENTS, damping_ratio_from_restitution
from .laws.normal import law_code, normal_law


@dataclass(frozen=True)
class Column:
    """One column of the table: its name, the Material / MaterialPair field it comes from, its
    units and how two materials' values are mixed."""

    name: str
    field: str | None
    units: str
    mixing: str


#: The columns, in kernel order.
COLUMNS = (
    Column("kn", "kn", "the normal law's (NormalLaw.stiffness_units)", "the law's mix (harmonic mean)"),
    Column("kt_ratio", "kt_ratio", "1", "mean"),
    Column("alpha", None, "1", "from the mean restitution (geometric), else the mean damping ratio"),
    Column("mu", "friction", "1", "min"),
    Column("mu_roll", "rolling_friction", "1", "min"),
    Column("eta_t", "tangential_viscosity", "N s/m", "mean"),
    Column("alpha_t", "tangential_damping_ratio", "1", "mean"),
    Column("damping", "damping", "code (DAMPING_TREATMENTS)", "equal, or set by the pair"),
    Column("law", "normal_law", "code (laws.normal.law_code)", "equal, or set by the pair"),
    Column("per_node", None, "flag (NormalLaw.per_node)", "the law's"),
)
INDEX = {c.name: k for k, c in enumerate(COLUMNS)}
N_PARAMS = len(COLUMNS)
P_KN, P_KT_RATIO, P_ALPHA, P_MU, P_MU_ROLL, P_ETA_T, P_ALPHA_T, P_DAMPING, P_LAW, P_PER_NODE = (
    INDEX[n] for n in ("kn", "kt_ratio", "alpha", "mu", "mu_roll", "eta_t", "alpha_t", "damping", "law", "per_node")
)
_MIX = {"mean": lambda a, b: 0.5 * (a + b), "min": min}
#: Columns that must be >= 0.
_NON_NEGATIVE = [INDEX[c] for c in ("kt_ratio", "alpha", "mu", "mu_roll", "eta_t", "alpha_t")]


@dataclass(frozen=True, eq=False)
class PairTable:
    """Law parameters per material pair.

    Attributes
    ----------
    values : ndarray, shape (M, M, N_PARAMS)
        The table the contact loop reads (columns :data:`COLUMNS`).
    materials : tuple of str
        Material names in index order.
    laws : tuple of tuple of str
        ``laws[a][b]``: the normal law of the pair.
    used : dict
        Sets of the normal laws, damping treatments (``"none"`` for undamped pairs) and
        tangential laws in use, and whether friction and rolling resistance appear anywhere.
    """

    values: np.ndarray
    materials: tuple
    laws: tuple
    used: dict

    def column(self, name: str) -> np.ndarray:
        """The (M, M) values of the column called ``name``."""
        if name not in INDEX:
            raise SceneError(f"pair table: no column {name!r} (columns: {list(INDEX)})")
        return self.values[..., INDEX[name]]

    def law(self, a: int, b: int):
        """The :class:`~lsdem.engine.laws.normal.NormalLaw` of material pair (a, b)."""
        return normal_law(self.laws[a][b])

    @classmethod
    def from_scene(cls, scene) -> PairTable:
        """Mix every pair of the scene's materials, apply its overrides and check the result."""
        mats = scene.materials
        n = len(mats)
        values = np.zeros((n, n, N_PARAMS))
        laws = [[""] * n for _ in range(n)]
        overrides = {}
        for pair in scene.material_pairs:
            a, b = (scene.material_index[m] for m in pair.materials)
            overrides[(a, b)] = overrides[(b, a)] = pair
        used = {"normal": set(), "damping": set(), "tangential": set(), "friction": False, "rolling": False}
        for a in range(n):
            for b in range(n):
                ma, mb = mats[a], mats[b]
                where = f"material pair ({ma.name}, {mb.name})"
                o = overrides.get((a, b))

                def pick(name, mixed, o=o):
                    v = getattr(o, name, None) if o is not None else None
                    return mixed if v is None else v

                name = pick("normal_law", ma.normal_law if ma.normal_law == mb.normal_law else None)
                treat = pick("damping", ma.damping if ma.damping == mb.damping else None)
                if name is None or treat is None:
                    raise SceneError(
                        f"{where}: the materials use different normal laws or damping treatments; "
                        "add a [[material_pairs]] entry that sets normal_law and damping"
                    )
                law = normal_law(name, f"{where}.normal_law")
                if treat not in DAMPING_TREATMENTS:
                    raise SceneError(f"{where}.damping must be one of {sorted(DAMPING_TREATMENTS)}; got {treat!r}")
                if ma.tangential != mb.tangential:
                    raise SceneError(
                        f"{where}: one scene uses one tangential regularisation; got "
                        f"{ma.tangential!r} and {mb.tangential!r}"
                    )
                if o is not None and o.damping_ratio is not None:
                    alpha = o.damping_ratio
                elif o is not None and o.restitution is not None:
                    alpha = damping_ratio_from_restitution(o.restitution, treat)
                elif ma.restitution is not None and mb.restitution is not None:
                    alpha = damping_ratio_from_restitution(math.sqrt(ma.restitution * mb.restitution), treat)
                else:
                    alpha = 0.5 * (ma.alpha + mb.alpha)
                row = {
                    "kn": pick("kn", law.mix(ma.kn, mb.kn)),
                    "alpha": alpha,
                    "damping": DAMPING_TREATMENTS[treat],
                    "law": law_code(name),
                    "per_node": 1.0 if law.per_node else 0.0,
                }
                for c in COLUMNS:
                    if c.name not in row:
                        row[c.name] = pick(c.field, _MIX[c.mixing](getattr(ma, c.field), getattr(mb, c.field)))
                values[a, b] = [row[c.name] for c in COLUMNS]
                laws[a][b] = name
                v = values[a, b]
                if not (np.all(np.isfinite(v)) and v[P_KN] > 0 and np.all(v[_NON_NEGATIVE] >= 0)):
                    raise SceneError(f"{where}: invalid parameters { {c.name: float(x) for c, x in zip(COLUMNS, v)} }")
                used["normal"].add(name)
                used["damping"].add(treat if alpha > 0 else "none")
                if v[P_MU] > 0:
                    used["friction"] = True
                    used["tangential"].add(ma.tangential)
                if v[P_MU_ROLL] > 0:
                    used["rolling"] = True
        return cls(values=values, materials=tuple(m.name for m in mats), laws=tuple(tuple(r) for r in laws), used=used)
