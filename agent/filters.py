"""Small discrete filters for the per-step path: plain floats, no numpy, no scipy.

A :class:`DigitalFilter` realises a :class:`agent.discretize.DiscreteTF` in the
transposed direct form II.  Coefficients are copied to tuples once; ``step`` is a
few multiply-adds on Python floats.
"""

from __future__ import annotations

from agent.discretize import DiscreteTF
from agent.errors import InputError

__all__ = ["DigitalFilter", "DelayLine", "df2t_state_space"]


def df2t_state_space(tf: DiscreteTF) -> tuple[list, list, list, float]:
    """The state space of :class:`DigitalFilter`'s own states: out = C s + D x, s+ = A s + B x.

    With b, a the coefficients (a_0 = 1): out = b_0 x + s_0, s_i+ = b_{i+1} x - a_{i+1} out + s_{i+1};
    so A[i][0] = -a_{i+1}, A[i][i+1] = 1, B[i] = b_{i+1} - a_{i+1} b_0, C = e_0, D = b_0.
    Plain lists (the batched sweep composes them per case).
    """
    n = tf.order
    b0 = tf.num[0]
    a_rows = [[0.0] * n for _ in range(n)]
    b_col = [0.0] * n
    for i in range(n):
        a_rows[i][0] = -tf.den[i + 1]
        if i + 1 < n:
            a_rows[i][i + 1] = 1.0
        b_col[i] = tf.num[i + 1] - tf.den[i + 1] * b0
    c_row = [1.0 if i == 0 else 0.0 for i in range(n)]
    return a_rows, b_col, c_row, b0


class DigitalFilter:
    """y[k] = G(z) x[k], transposed direct form II.

    Parameters
    ----------
    tf : DiscreteTF
        Proper transfer function (monic denominator).
    """

    __slots__ = ("tf", "_b0", "_taps", "_state", "_n")

    def __init__(self, tf: DiscreteTF) -> None:
        self.tf = tf
        self._b0 = tf.num[0]
        self._n = tf.order
        # (b_i, a_i) for i = 1..n
        self._taps = tuple(zip(tf.num[1:], tf.den[1:]))
        self._state = [0.0] * self._n

    def retune(self, tf: DiscreteTF) -> None:
        """Swap the coefficients for another filter of the same order, keeping the state (gain scheduling)."""
        if tf.order != self._n:
            raise InputError(f"filter: retune needs order {self._n} (got {tf.order})")
        self.tf = tf
        self._b0 = tf.num[0]
        self._taps = tuple(zip(tf.num[1:], tf.den[1:]))

    def reset(self, input_value: float = 0.0) -> None:
        """Reset to rest, or to the steady state for a constant ``input_value``.

        The steady state needs a finite DC gain; for a pole at z = 1 the state is
        set to zero.
        """
        n = self._n
        state = [0.0] * n
        if input_value != 0.0 and n:
            gain = self.tf.dc_gain()
            if gain != float("inf"):
                out = gain * input_value
                # s_{n-1} = b_n x - a_n y ; s_{i-1} = b_i x - a_i y + s_i
                acc = 0.0
                for i in range(n - 1, -1, -1):
                    b_i, a_i = self._taps[i]
                    acc = b_i * input_value - a_i * out + acc
                    state[i] = acc
        self._state = state

    def output(self) -> float:
        """Next output of a strictly proper filter, before its input is known."""
        return self._state[0] if self._n else 0.0

    def step(self, value: float) -> float:
        """Feed one input sample; return the output sample."""
        state = self._state
        out = self._b0 * value + (state[0] if self._n else 0.0)
        n = self._n
        taps = self._taps
        for i in range(n - 1):
            b_i, a_i = taps[i]
            state[i] = b_i * value - a_i * out + state[i + 1]
        if n:
            b_n, a_n = taps[n - 1]
            state[n - 1] = b_n * value - a_n * out
        return out


class DelayLine:
    """Pure delay of a whole number of samples, z^-N (ring buffer).

    The values are usually floats; any object can be carried (the sensor line
    carries (deviation, arc length) pairs).
    """

    __slots__ = ("steps", "_buffer", "_index")

    def __init__(self, steps: int) -> None:
        if steps < 0:
            raise InputError(f"delay: must be >= 0 samples (got {steps})")
        self.steps = int(steps)
        self._buffer = [0.0] * self.steps
        self._index = 0

    def reset(self, fill_value=0.0) -> None:
        """Empty the line, or fill it with a constant (steady-state start)."""
        self._buffer = [fill_value] * self.steps
        self._index = 0

    def fill(self, history) -> None:
        """Set the contents from a sequence, oldest first (len == steps)."""
        history = list(history)
        if len(history) != self.steps:
            raise InputError(f"delay: history needs {self.steps} values (got {len(history)})")
        self._buffer = history
        self._index = 0

    def step(self, value):
        """Push ``value``; return the value pushed ``steps`` samples ago."""
        if not self.steps:
            return value
        buffer = self._buffer
        index = self._index
        out = buffer[index]
        buffer[index] = value
        index += 1
        self._index = 0 if index == self.steps else index
        return out
