"""The phase model (icemelt.core.phase): the enthalpy the builder starts from gives back
its temperature on the device, the kinds change exactly at 0 and L, and the unmelted
share is the same on the host (io/melt.py) and on the device (the diagnostics)."""
import numpy as np
import pytest
import taichi as ti

from icemelt.core.phase import PhaseModel
from icemelt.core.state import KIND_AIR, KIND_ICE, KIND_SOLID, KIND_WATER

C = np.array([1005.0, 4186.0, 2050.0 / 40.0, 800.0], np.float64)   # by kind, ice sped up
assert (KIND_WATER, KIND_AIR, KIND_ICE, KIND_SOLID) == (0, 1, 2, 3)


def _device(phase, kind, h):
    """(T, next kind, unmelted share) of each particle, on the device."""
    n = len(kind)
    k_f, h_f = ti.field(ti.i32, n), ti.field(ti.f32, n)
    T_f, nk_f, u_f = ti.field(ti.f32, n), ti.field(ti.i32, n), ti.field(ti.f32, n)
    c_f = ti.field(ti.f32, 4)
    k_f.from_numpy(np.asarray(kind, np.int32))
    h_f.from_numpy(np.asarray(h, np.float32))
    c_f.from_numpy(C.astype(np.float32))

    @ti.kernel
    def run():
        for i in range(n):
            k = k_f[i]
            T_f[i] = phase.temperature(k, h_f[i], c_f[KIND_ICE], c_f[KIND_WATER], c_f[k])
            nk_f[i] = phase.next_kind(k, h_f[i])
            u_f[i] = phase.unmelted(h_f[i])

    run()
    return T_f.to_numpy(), nk_f.to_numpy(), u_f.to_numpy()


@pytest.mark.parametrize("refreezing", [False, True])
def test_enthalpy_gives_back_its_temperature_and_kinds_change_at_0_and_L(refreezing):
    phase = PhaseModel(latent=334000.0 / 40.0, t_melt=0.0, refreezing=refreezing)
    L = phase.latent
    kind = np.array([KIND_ICE, KIND_ICE, KIND_WATER, KIND_WATER, KIND_AIR, KIND_SOLID])
    T = np.array([-5.0, 0.0, 0.0, 30.0, 20.0, 70.0])
    h = phase.enthalpy(kind, T, C)
    np.testing.assert_allclose(h, [C[KIND_ICE] * -5.0, 0.0, L, L + C[KIND_WATER] * 30.0,
                                   C[KIND_AIR] * 20.0, C[KIND_SOLID] * 70.0], rtol=1e-6)
    T_dev, nk, u = _device(phase, kind, h)
    np.testing.assert_allclose(T_dev, T, atol=1e-4)
    np.testing.assert_array_equal(nk, kind)               # nothing at its boundary moves
    # at the boundaries: ice at h = L melts, just below it stays (and stays at T_m);
    # water below 0 freezes only with refreezing
    kind2 = np.array([KIND_ICE, KIND_ICE, KIND_ICE, KIND_WATER, KIND_WATER])
    h2 = np.array([L, L * (1 - 1e-6), 0.5 * L, -1.0, 1.0], np.float32)
    T2, nk2, u2 = _device(phase, kind2, h2)
    expect = [KIND_WATER, KIND_ICE, KIND_ICE, KIND_ICE if refreezing else KIND_WATER, KIND_WATER]
    np.testing.assert_array_equal(nk2, expect)
    assert T2[1] == T2[2] == 0.0
    # water below 0: supercooled without refreezing, the ice branch with it
    want = -1.0 / C[KIND_ICE] if refreezing else (-1.0 - L) / C[KIND_WATER]
    assert T2[3] == pytest.approx(want, rel=1e-5)
    # the unmelted share: host and device alike, 1 below 0, 0 from L on
    np.testing.assert_allclose(u2, phase.unmelted_np(h2), atol=1e-7)
    np.testing.assert_allclose(phase.unmelted_np([-10.0, 0.0, 0.25 * L, L, 2 * L]),
                               [1.0, 1.0, 0.75, 0.0, 0.0])


def test_of_scene_and_of_run_folder_data_agree():
    from icemelt.scene import scene_from_dict

    scene = scene_from_dict({"domain": {"lo": [0, 0, 0], "hi": [0.1, 0.1, 0.1]}, "spacing": 0.02,
                             "heat": {"melt_speedup": 400.0, "refreezing": True}}).scene
    a = PhaseModel.of_scene(scene)
    b = PhaseModel.of_heat_data(scene.heat.model_dump())
    assert a == b and a.latent == pytest.approx(334000.0 / 400.0) and a.refreezing
