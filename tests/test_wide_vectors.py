"""risefly.jit.wide_vectors: the vector-width request of the batched engine's functions.

The batched lanes' agreement with the single runs (whatever the vector width) is in
test_montecarlo.py and test_lanegen.py; here: the request reaches LLVM, it widens the machine code
where the machine has 512-bit vectors, and the lanes of each law carry it or not as the law says.
"""

from __future__ import annotations

import re

import llvmlite.binding as llvm
import numpy as np
import pytest
from numba import njit

from risefly.controllers import CONTROLLERS
from risefly.jit import WIDE_BITS, wide_vectors
from risefly.montecarlo import lanegen


def _madd(a, b, out):
    for k in range(out.shape[0]):
        for ll in range(64):  # a lane loop: 64 lanes, a constant, as the batched engine's
            out[k, ll] = a[k, ll] * b[k, ll] + out[k, ll]


def _madd_wide(a, b, out):
    wide_vectors()
    for k in range(out.shape[0]):
        for ll in range(64):
            out[k, ll] = a[k, ll] * b[k, ll] + out[k, ll]


def _lanes(asked: bool):
    compiled = njit(cache=False)(_madd_wide if asked else _madd)
    args = tuple(np.ones((5, 64)) for _ in range(3))
    compiled(*args)
    return compiled, compiled.signatures[0], args


def test_the_request_is_an_attribute_of_the_calling_function_only():
    fn, sig, args = _lanes(True)
    assert f'"prefer-vector-width"="{WIDE_BITS}"' in fn.inspect_llvm(sig)
    plain, psig, _ = _lanes(False)
    assert "prefer-vector-width" not in plain.inspect_llvm(psig)
    assert np.array_equal(args[2], np.full((5, 64), 2.0))  # and it runs: out = a b + out


@pytest.mark.skipif("+avx512f" not in llvm.get_host_cpu_features().flatten(), reason="no 512-bit vectors here")
def test_on_an_avx512_machine_the_lane_loop_uses_512_bit_registers():
    fn, sig, _ = _lanes(True)
    assert re.search(r"\bzmm\d+", fn.inspect_asm(sig)), "the requested width did not reach the machine code"


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_each_laws_lanes_ask_for_wide_vectors_unless_the_law_says_not(name):
    cls = CONTROLLERS[name]
    entry = lanegen.lane_source(cls).split(f"def lanes_{cls.name}(")[1]
    assert ("wide_vectors()" in entry) == cls.wide_lanes
    assert CONTROLLERS["robust_selftuning"].wide_lanes is False  # measured slower in 512-bit lanes
