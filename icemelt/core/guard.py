"""The step's one host read: maxima for the next time step and the blow-up checks.

Every stage that can see a bad state writes into one small i32 field, ``stats``; the
solver reads it back once per step (:meth:`StepGuard.read`), which on a GPU is the
step's only device-to-host round trip, and :meth:`StepGuard.check` turns what it
holds into a :class:`SimulationBlowUp` (one message per cause, in a fixed order).

Maxima are stored as float bits: for non-negative floats the integer order is the
float order, and an integer atomic max is far cheaper than a float one on every
backend (Metal and Vulkan have no f32 atomic max at all on some devices).
"""
from dataclasses import dataclass

import numpy as np
import taichi as ti

#: Slots of StepGuard.stats. Of the particles' displacements d since the neighbour
#: candidates were collected: D2_MOVED max |d|^2; D_POS + k / D_NEG + k max of d_k and
#: of -d_k (at least 0) for axis k, the box the displacements lie in.
(A2_FLUID, V2_FLUID, BAD_FLUID, BAD_ENTHALPY, V2_RIGID, BAD_RIGID, ESCAPED_RIGID,
 D2_MOVED) = range(8)
D_POS, D_NEG = 8, 11
N_SLOTS = 14


class SimulationBlowUp(RuntimeError):
    """The state went bad (NaN/inf, particles lost, dt collapsed)."""

    def __init__(self, message: str, stage: str, frame: int, n_bad: int):
        super().__init__(message)
        self.stage, self.frame, self.n_bad = stage, frame, n_bad


@dataclass(frozen=True)
class StepReport:
    """What one step's stats say: max |a| (m/s^2) and max |v| (m/s) of everything that
    moves, the counts of bad particles per cause, and how far the particles have moved
    since the neighbour candidates were collected (0 without a skin): the largest
    displacement and the diagonal of the box that holds all displacements (m), each a
    bound on how much the distance of two particles has changed, over 2 and over 1
    (:func:`icemelt.core.candidates.lists_stale`)."""

    a_max: float
    v_max: float
    bad_fluid: int
    bad_enthalpy: int
    bad_rigid: int
    escaped: int
    moved_max: float = 0.0
    moved_spread: float = 0.0


@ti.data_oriented
class StepGuard:
    """Owner of the per-step stats field; stages write it through the ``ti.func``s."""

    def __init__(self):
        self.stats = ti.field(ti.i32, N_SLOTS)
        # The stages write one 0-D field per slot, which the read packs into stats:
        # Taichi keeps a thread-local copy of an atomic max or add into a 0-D field
        # and combines the copies once per thread, where an atomic into an element of
        # stats costs a contended cache line per particle (2.6 ms of the 3.7 ms of the
        # 100k dam break's integrate pass on 2 CPU threads; docs/performance.md).
        self._slots = [ti.field(ti.i32, ()) for _ in range(N_SLOTS)]

    @ti.func
    def reset(self, slot: ti.template()):
        ti.static(self._slots)[slot][None] = 0

    @ti.func
    def max_bits(self, slot: ti.template(), value_sq):
        """slot = max(slot, bits of value_sq) (value_sq >= 0)."""
        ti.atomic_max(ti.static(self._slots)[slot][None], ti.bit_cast(value_sq, ti.i32))

    @ti.func
    def count(self, slot: ti.template()):
        ti.atomic_add(ti.static(self._slots)[slot][None], 1)

    @ti.func
    def count_bad_enthalpy(self):
        self.count(BAD_ENTHALPY)

    @ti.kernel
    def _pack(self):
        for s in ti.static(range(N_SLOTS)):
            self.stats[s] = ti.static(self._slots)[s][None]

    def read(self) -> StepReport:
        """Copy the stats to the host (the step's one read) as a :class:`StepReport`."""
        self._pack()
        raw = self.stats.to_numpy().astype(np.int32)
        sq = raw.view(np.float32)
        v2 = max(sq[V2_FLUID], sq[V2_RIGID])   # float32, as the particles' speeds
        box = sq[D_POS:D_POS + 3].astype(np.float64) + sq[D_NEG:D_NEG + 3]
        return StepReport(a_max=float(np.sqrt(sq[A2_FLUID])), v_max=float(np.sqrt(v2)),
                          bad_fluid=int(raw[BAD_FLUID]), bad_enthalpy=int(raw[BAD_ENTHALPY]),
                          bad_rigid=int(raw[BAD_RIGID]), escaped=int(raw[ESCAPED_RIGID]),
                          moved_max=float(np.sqrt(sq[D2_MOVED])),
                          moved_spread=float(np.sqrt(box @ box)))

    @staticmethod
    def check(r: StepReport, frame: int, step: int) -> None:
        """Raise :class:`SimulationBlowUp` for the first bad thing ``r`` shows: a NaN/inf
        enthalpy (stage phase), ice that left the domain (stage rigid), a NaN/inf
        position or velocity (stage integrate)."""
        if r.bad_enthalpy:
            raise SimulationBlowUp(
                f"blow-up in stage 'phase' at frame {frame}, step {step}: "
                f"{r.bad_enthalpy} particles with a NaN/inf enthalpy", "phase", frame,
                r.bad_enthalpy)
        n_bad = r.bad_fluid + r.bad_rigid
        if r.escaped and not n_bad:
            raise SimulationBlowUp(
                f"blow-up in stage 'rigid' at frame {frame}, step {step}: "
                f"{r.escaped} ice particles left the domain (a rigid body passed "
                f"through a wall)", "rigid", frame, r.escaped)
        if n_bad:
            raise SimulationBlowUp(
                f"blow-up in stage 'integrate' at frame {frame}, step {step}: "
                f"{n_bad} particles with NaN/inf position or velocity", "integrate", frame, n_bad)

    @staticmethod
    def check_dt(dt: float, min_dt: float, a_max: float, frame: int, step: int) -> None:
        """Raise when the next time step ``dt`` (s) fell below ``time.min_dt``."""
        if dt < min_dt:
            raise SimulationBlowUp(
                f"blow-up at frame {frame}, step {step}: time step {dt:.3g} s fell below "
                f"time.min_dt = {min_dt:.3g} s (max |a| = {a_max:.3g} m/s^2)", "dt", frame, 0)

    @staticmethod
    def check_overflow(overflow: int, max_neighbors: int, frame: int) -> None:
        """Raise when particle-steps of the last frame had more neighbours than a list holds
        (read once per frame)."""
        if overflow:
            raise SimulationBlowUp(
                f"blow-up at frame {frame}: {overflow} particle-steps had more than "
                f"{max_neighbors} neighbours (particles crushed together)", "neighbors",
                frame, overflow)
