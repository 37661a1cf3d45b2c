"""Gaussian noise floors, one reproducible stream per channel, compiled.

The DAQ adds a white noise floor to every kept sample of every channel; numpy's
generator costs more than the whole anti-alias filter bank for that, so the noise is
drawn here inside the compiled DAQ loop: Marsaglia and Tsang's ziggurat (128 layers,
J. Stat. Softw. 5(8), 2000) on a splitmix64 stream per channel, two 32-bit draws from
each 64-bit output (the mix costs as much as the ziggurat's table step). One state per channel
means the noise a channel gets does not depend on how the record is cut into blocks
nor on the other channels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

_M1 = 2147483648.0  # 2^31
_R = 3.442619855899


def _tables() -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    kn = np.zeros(128)
    wn = np.zeros(128)
    fn = np.zeros(128)
    dn = _R
    tn = dn
    vn = 9.91256303526217e-3
    q = vn / math.exp(-0.5 * dn * dn)
    kn[0] = (dn / q) * _M1
    kn[1] = 0.0
    wn[0] = q / _M1
    wn[127] = dn / _M1
    fn[0] = 1.0
    fn[127] = math.exp(-0.5 * dn * dn)
    for i in range(126, 0, -1):
        dn = math.sqrt(-2.0 * math.log(vn / dn + math.exp(-0.5 * dn * dn)))
        kn[i + 1] = (dn / tn) * _M1
        tn = dn
        fn[i] = math.exp(-0.5 * dn * dn)
        wn[i] = dn / _M1
    return kn, wn, fn


KN, WN, FN = _tables()


@njit(cache=True, inline="always")
def _mix(s):
    """splitmix64's output for the advanced state ``s``."""
    z = s
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def _gaussian(hz, s):
    """The ziggurat's normal for the 32-bit draw ``hz`` (in [-2^31, 2^31)) and the
    stream state ``s``, advanced where a draw falls outside its layer's rectangle
    (about 1 in 80): (x, s)."""
    gold = np.uint64(0x9E3779B97F4A7C15)
    iz = hz & 127
    while True:
        if abs(hz) < KN[iz]:
            return hz * WN[iz], s
        x = hz * WN[iz]
        if iz == 0:  # the base strip's tail beyond r
            while True:
                s = s + gold
                u1 = (float(_mix(s) >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)
                s = s + gold
                u2 = (float(_mix(s) >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)
                x = -math.log(u1) / _R
                y = -math.log(u2)
                if y + y >= x * x:
                    break
            return (_R + x if hz > 0 else -_R - x), s
        s = s + gold
        u = (float(_mix(s) >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)
        if FN[iz] + u * (FN[iz - 1] - FN[iz]) < math.exp(-0.5 * x * x):
            return x, s
        s = s + gold
        hz = np.int64(_mix(s) >> np.uint64(32)) - 2147483648
        iz = hz & 127


_HALF = np.uint64(0xFFFFFFFF)
_SPARE = np.uint64(1 << 32)  # marks a stored spare half


@njit(cache=True)
def draw_into(state: NDArray[np.uint64], c: int, out: NDArray[np.float64], scale: float) -> None:
    """out[j] = scale * channel ``c``'s next standard normal draws.

    ``state[c]`` = (splitmix64 state, spare): each 64-bit output gives two 32-bit
    draws, upper half first; a half left over at the end of a call is kept as the
    spare (with a marker bit) and used first by the next call, so the draws do not
    depend on how a record is cut into calls. The state stays in registers through
    the loop and is written back once."""
    gold = np.uint64(0x9E3779B97F4A7C15)
    s = state[c, 0]
    spare = state[c, 1]
    m = out.size
    j = 0
    if m > 0 and spare != np.uint64(0):
        x, s = _gaussian(np.int64(spare & _HALF) - 2147483648, s)
        out[0] = scale * x
        spare = np.uint64(0)
        j = 1
    while j + 2 <= m:
        s = s + gold
        z = _mix(s)
        x, s = _gaussian(np.int64(z >> np.uint64(32)) - 2147483648, s)
        out[j] = scale * x
        x, s = _gaussian(np.int64(z & _HALF) - 2147483648, s)
        out[j + 1] = scale * x
        j += 2
    if j < m:
        s = s + gold
        z = _mix(s)
        x, s = _gaussian(np.int64(z >> np.uint64(32)) - 2147483648, s)
        out[j] = scale * x
        spare = _SPARE | (z & _HALF)
    state[c, 0] = s
    state[c, 1] = spare


def channel_states(seed: int, n_channels: int) -> NDArray[np.uint64]:
    """Independent starting states per channel, from one seed: (n_channels, 2), the
    splitmix64 state and an empty spare (:func:`draw_into`)."""
    ss = np.random.SeedSequence(seed)
    out = np.zeros((n_channels, 2), np.uint64)
    out[:, 0] = ss.generate_state(n_channels, dtype=np.uint64)
    return out


@njit(cache=True)
def fill_normal(state: NDArray[np.uint64], out: NDArray[np.float64]) -> None:
    """out[:, c] = channel c's next draws (for tests and callers outside the DAQ loop)."""
    for c in range(out.shape[1]):
        draw_into(state, c, out[:, c], 1.0)
