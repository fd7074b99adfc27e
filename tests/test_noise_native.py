"""The compiled random draws of a sensor tick against the Generator methods they stand for
(``follow_env.sensors.common``: ``draw_noise`` and ``noise_native``).

Robot ``i`` of a tick draws ``standard_normal(out=normals[i])`` then ``random(out=uniforms[i])``
from its own generator; the compiled call makes the same fills on the same ``bitgen_t``, so
the numbers and the generators' states afterwards are bit-identical.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
from conftest import check_native_switch
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.sensors import common
from follow_env.sensors.common import draw_noise, use_native_draws

requires_native = pytest.mark.skipif(
    not common.NOISE_NATIVE,
    reason="follow_env.sensors.noise_native is not built (pip install -e . needs a C compiler) "
           "or FOLLOW_ENV_NATIVE=0: only the Generator methods are available")


def generators(seeds: list[int]) -> list[np.random.Generator]:
    """One generator per seed; PCG64 by default, the other bit generators of numpy too."""
    kinds = (np.random.PCG64, np.random.PCG64DXSM, np.random.Philox, np.random.SFC64,
             np.random.MT19937)
    return [np.random.Generator(kinds[k % len(kinds)](seed)) for k, seed in enumerate(seeds)]


def by_methods(rngs, n_normal: int, n_uniform: int, mask=None):
    with use_native_draws(False):
        return draw_noise(rngs, n_normal, n_uniform, mask)


@requires_native
@settings(max_examples=40, deadline=None)
@given(seeds=st.lists(st.integers(0, 2**32 - 1), min_size=1, max_size=9),
       n_normal=st.integers(0, 40), n_uniform=st.integers(0, 40), ticks=st.integers(1, 3),
       masked=st.booleans(), data=st.data())
def test_compiled_draws_are_the_methods(seeds, n_normal, n_uniform, ticks, masked, data):
    compiled, methods = generators(seeds), generators(seeds)
    for _ in range(ticks):
        mask = (np.array(data.draw(st.lists(st.booleans(), min_size=len(seeds),
                                            max_size=len(seeds))))
                if masked else None)
        with use_native_draws(True):
            got = draw_noise(compiled, n_normal, n_uniform, mask)
        want = by_methods(methods, n_normal, n_uniform, mask)
        for a, b in zip(got, want):
            assert a.shape == b.shape and a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)
        for a, b in zip(compiled, methods):
            np.testing.assert_equal(a.bit_generator.state, b.bit_generator.state)


@requires_native
def test_hand_checked_draws():
    rng = np.random.default_rng(5)
    normals, uniforms = draw_noise([np.random.default_rng(4), rng], 3, 2,
                                   np.array([False, True]))
    check = np.random.default_rng(5)
    np.testing.assert_array_equal(normals, [[0.0] * 3, check.standard_normal(3)])
    np.testing.assert_array_equal(uniforms, [[0.0] * 2, check.random(2)])


@requires_native
def test_a_busy_generator_is_drawn_through_its_methods():
    """The kernel stops before a generator whose lock another thread holds (it cannot wait
    for it); ``draw_noise`` draws that one and the rest through the methods, which wait."""
    seeds = [1, 2, 3, 4]
    compiled, methods = generators(seeds), generators(seeds)
    held, release = threading.Event(), threading.Event()

    def hold(rng: np.random.Generator) -> None:
        with rng.bit_generator.lock:  # an RLock: only another thread makes it busy
            held.set()
            release.wait(5.0)

    holder = threading.Thread(target=hold, args=(compiled[2],))
    holder.start()
    assert held.wait(5.0)
    normals, uniforms = np.zeros((4, 3)), np.zeros((4, 2))
    assert common._NOISE_EXTENSION.draw(compiled, None, normals, uniforms) == 2
    assert (normals[2:] == 0.0).all() and (uniforms[2:] == 0.0).all()
    release.set()
    holder.join()
    compiled = generators(seeds)
    held.clear()
    release.clear()
    holder = threading.Thread(target=hold, args=(compiled[1],))
    holder.start()
    assert held.wait(5.0)
    threading.Timer(0.05, release.set).start()
    got = draw_noise(compiled, 3, 2)
    holder.join()
    for a, b in zip(got, by_methods(methods, 3, 2)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(compiled, methods):
        np.testing.assert_equal(a.bit_generator.state, b.bit_generator.state)


@requires_native
def test_bad_arguments_are_named():
    kernel = common._NOISE_EXTENSION
    rngs = generators([1, 2])
    with pytest.raises(TypeError, match="normals"):
        kernel.draw(rngs, None, np.zeros((2, 3), dtype=np.float32), np.zeros((2, 1)))
    with pytest.raises(TypeError, match="uniforms"):
        kernel.draw(rngs, None, np.zeros((2, 3)), np.zeros((2, 4))[:, ::2])
    with pytest.raises(ValueError, match="one row per generator"):
        kernel.draw(rngs, None, np.zeros((3, 3)), np.zeros((3, 1)))
    with pytest.raises(IndexError, match="row 2"):
        kernel.draw(rngs, [0, 2], np.zeros((2, 3)), np.zeros((2, 1)))
    with pytest.raises(AttributeError):
        kernel.draw([object(), object()], None, np.zeros((2, 3)), np.zeros((2, 1)))


def test_environment_switch():
    script = ("import numpy as np; from follow_env.sensors import common; "
              "a, b = common.draw_noise([np.random.default_rng(3)], 2, 1); "
              "print(common.NOISE_NATIVE, a[0].round(6).tolist(), b[0].round(6).tolist())")
    rng = np.random.default_rng(3)
    numbers = f"{rng.standard_normal(2).round(6).tolist()} {rng.random(1).round(6).tolist()}"
    check_native_switch("follow_env.sensors.noise_native", script,
                        lambda used: f"{used} {numbers}")
    if not common.NOISE_NATIVE:
        with pytest.raises(RuntimeError, match="not loaded"), use_native_draws(True):
            pass
