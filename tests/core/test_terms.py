"""The term machinery (icemelt.core.terms): accumulators, enabled terms, their limits."""
import math

import pytest
import taichi as ti

from icemelt.core.terms import Term, TermContext, accumulator, term_params
from icemelt.core.timestep import LIMIT_NAMES, StepLimits
from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation
from icemelt.thermal.heat import HEAT_TERMS


class _A(Term, name="a", stage="heat", always=True):
    fields = {"q": ti.f32}


class _B(Term, name="b", stage="heat"):
    fields = {"q": ti.f32}


def test_accumulator_refuses_a_field_two_terms_declare():
    """Two terms writing one field would add into each other's sums."""
    accumulator({"T": ti.f32}, [_A.__new__(_A)])
    with pytest.raises(ValueError, match="'q' of term 'b'"):
        accumulator({"T": ti.f32}, [_A.__new__(_A), _B.__new__(_B)])
    with pytest.raises(ValueError, match="'q' of term 'a' is already"):
        accumulator({"T": ti.f32, "q": ti.f32}, [_A.__new__(_A)])


def test_class_line_states_the_term_and_always_means_on():
    assert (_A.name, _A.stage, _B.name) == ("a", "heat", "b")
    ctx = TermContext(scene=None, h=0.04)
    assert _A.params_of(None, ctx) is True and _B.params_of(None, ctx) is None
    assert term_params([_A, _B], None, ctx) == (("a", True),)


def _scene(radiation: bool):
    return scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.2]}, "spacing": 0.04,
        "radiation": {"enabled": radiation},
        "objects": [{"kind": "ice", "temperature": -5.0,
                     "primitive": {"type": "box", "size": [0.08, 0.08, 0.08]},
                     "position": [0.1, 0.1, 0.06]}]})


def test_only_enabled_terms_are_built_and_limit_the_step():
    """The heat pass builds conduction always and radiation only when the scene turns it
    on; the radiation term's own limit reaches the step limits by its name."""
    assert [c.name for c in HEAT_TERMS] == ["conduction", "radiation"]
    off = Simulation(_scene(False))
    assert [t.name for t in off.heat.terms] == ["conduction"]
    assert not hasattr(off.heat, "radiation")
    assert off.model.thermal.term_limits() == ()
    on = Simulation(_scene(True))
    assert [t.name for t in on.heat.terms] == ["conduction", "radiation"]
    (name, limit), = on.model.thermal.term_limits()
    assert name == "radiation" and limit == on.heat.radiation.dt_limit()
    # dt <= 0.25 m c / (4 eps sigma T^3 6 s^2): ice at 20 degC room, s = 4 cm
    s, eps, sigma, t_hot = 0.04, 0.97, 5.670374419e-8, 293.15
    mc = min(999.84 * 4218.0, 916.7 * 2050.0, 2700.0 * 790.0) * s ** 3
    assert limit == pytest.approx(0.25 * mc / (4 * eps * sigma * t_hot ** 3 * 6 * s * s), rel=1e-6)


def test_a_term_limit_is_named_when_it_sets_dt():
    lim = StepLimits(cfl=1.0, force=1.0, viscous=1.0, heat=1.0, dt=0.5, max_dt=math.inf,
                     terms=(("radiation", 0.5),))
    assert lim.limited_by() == "radiation"
    assert "radiation" in LIMIT_NAMES and LIMIT_NAMES.index("first step") == 5  # checkpoints keep the index


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    import re
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_every_term_cites_its_source_and_its_docs_section_exists():
    from pathlib import Path

    from icemelt.sph.wcsph import FORCE_TERMS

    root = Path(__file__).resolve().parents[2]
    for cls in (*HEAT_TERMS, *FORCE_TERMS):
        assert cls.name and cls.stage in ("heat", "forces") and cls.citation, cls
        path, _, anchor = cls.docs.partition("#")
        text = (root / path).read_text(encoding="utf-8")
        anchors = {_slug(line.lstrip("#")) for line in text.splitlines() if line.startswith("#")}
        assert anchor in anchors, (cls.name, anchor)
