"""Terms: the unit of the model's physics (docs/architecture.md, "Terms").

A term is one physical contribution to one pass of the step, in one file: its scene
keys turned into frozen parameters (``Params.of_scene``), its per-particle and pair
``ti.func``s, its time-step limit, its citation and the docs section that explains it.
A pass (the heat pass, :class:`icemelt.thermal.heat.HeatSolver`, and the force pass of
:class:`icemelt.sph.wcsph.WCSPH`) holds the list of its enabled terms and, at compile
time, calls every term at each point of its neighbour walk:

``publish(i, dt)``
    once per particle before any walk of the pass, in a loop of its own: what the
    particle's neighbours read of it this step (heat pass only);
``start(i, acc)``
    once per particle before its neighbour walk;
``pair(i, j, r_vec, r2, acc)``
    once per neighbour j of the walk (r_vec = x_i - x_j, r2 = |r_vec|^2);
``finish(i, acc)``
    once per particle after the walk; returns the term's contribution (W for heat, an
    acceleration in m/s^2 for forces);
``idle(i)``
    instead of the three above, for a particle the pass does not walk;
``reset()``
    once per pass, before the particles (serial).

``acc`` is one struct per particle with the pass's own fields and every term's
(:func:`accumulator`): a term declares the fields it keeps (``fields``) and reads and
writes only those and the pass's. Disabled terms are not in the list, so they cost
nothing and change no number of the others.

The model builder asks each candidate of a pass for its parameters
(``params_of(scene, ctx)``: frozen constants, or None when the scene leaves the term
off) and keeps them in the pass's parameters; the pass builds each enabled term from
them (``cls(pass_, params)``). The force terms read the SPH parameters the builder
fixed (``ctx.stage_params``), so the force pass asks them itself. Adding a term is one new file with a :class:`Term`
subclass and one line in the pass's list of candidates
(``icemelt.thermal.heat.HEAT_TERMS``, ``icemelt.sph.wcsph.FORCE_TERMS``); the radiation term
(:mod:`icemelt.thermal.radiation`) is the worked example.
"""
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Dict, Iterable, Optional, Tuple

import taichi as ti


@dataclass(frozen=True)
class TermContext:
    """What the model builder knows when it asks the terms for their parameters:
    the scene, the kernel radius ``h`` (m), the objects' world meshes (scene order),
    the materials table (:class:`icemelt.sim.materials.MaterialTable`), whether ice
    moves as rigid bodies, and the pass's own parameters built so far."""

    scene: Any
    h: float
    meshes: Tuple = ()
    materials: Any = None
    rigid: bool = False
    stage_params: Any = None


class Term:
    """Base of the terms of a pass (module docstring). Subclasses are
    ``@ti.data_oriented`` and override what they need; the defaults do nothing. A
    subclass states what it is in its class line, for example
    ``class Pressure(Term, name="pressure", stage="forces", always=True, citation=...,
    docs=...)``; ``always`` makes a term that every scene has (``params_of`` True)."""

    def __init_subclass__(cls, name: str = "", stage: str = "", citation: str = "",
                          docs: str = "", always: bool = False, **kwargs):
        super().__init_subclass__(**kwargs)
        for key, value in (("name", name), ("stage", stage), ("citation", citation),
                           ("docs", docs)):
            if value:
                setattr(cls, key, value)
        if always:
            cls.params_of = classmethod(lambda c, scene, ctx: True)

    def __init__(self, pass_, params):
        """The term of ``pass_`` (its ``particles``) with frozen ``params``."""
        self.particles = pass_.particles
        self.params = params

    #: short name: the scene section, log and time-step limit name
    name: ClassVar[str] = ""
    #: the pass it belongs to: "heat" or "forces"
    stage: ClassVar[str] = ""
    #: paper and equation the term implements
    citation: ClassVar[str] = ""
    #: the docs section that explains it
    docs: ClassVar[str] = ""
    #: accumulator fields this term keeps per particle: name -> Taichi type
    fields: ClassVar[Dict[str, object]] = {}
    #: whether ``pair`` can change anything for an air particle i; a pass leaves the
    #: terms that cannot out of its air particles' walks (fewer branches there)
    air_pairs: ClassVar[bool] = True

    @classmethod
    def params_of(cls, scene, ctx: TermContext) -> Optional[Any]:
        """The term's frozen constants for ``scene``; None when it is off."""
        return None

    def dt_limit(self) -> float:
        """Largest stable step this term allows (s); inf when it sets none."""
        return math.inf

    @ti.func
    def reset(self):
        pass

    @property
    def publishes(self) -> bool:
        """Whether :meth:`publish` writes anything (the pass skips its loop if no term's does)."""
        return type(self).publish is not Term.publish

    @ti.func
    def publish(self, i, dt):
        pass

    @ti.func
    def start(self, i, acc: ti.template()):
        pass

    @ti.func
    def pair(self, i, j, r_vec, r2, acc: ti.template()):
        pass

    @ti.func
    def finish(self, i, acc: ti.template()):
        return 0.0

    @ti.func
    def idle(self, i):
        pass


def term_params(candidates, scene, ctx: TermContext) -> Tuple[Tuple[str, Any], ...]:
    """(name, params) of every candidate term the scene enables, in list order."""
    out = []
    for cls in candidates:
        params = cls.params_of(scene, ctx)
        if params is not None:
            out.append((cls.name, params))
    return tuple(out)


def accumulator(base: Dict[str, object], terms: Iterable[Term]):
    """The pass's per-particle struct type: ``base`` fields and each term's
    ``fields``; a name two of them declare is refused (they would share it)."""
    merged = dict(base)
    for term in terms:
        for key, dtype in term.fields.items():
            if key in merged:
                raise ValueError(f"accumulator field {key!r} of term {term.name!r} is "
                                 f"already declared")
            merged[key] = dtype
    return ti.types.struct(**merged)
