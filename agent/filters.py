"""Small discrete filters for the per-step path: plain floats, no numpy, no scipy.

A :class:`DigitalFilter` realises a :class:`dobdrive.agent.discretize.DiscreteTF` in the
transposed direct form II.  Coefficients are copied to tuples once; ``step`` is a
few multiply-adds on Python floats.
"""

from __future__ import annotations

from functools import cache

from dobdrive.agent.discretize import DiscreteTF
from dobdrive.agent.errors import InputError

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


@cache
def _unrolled_step(order: int):
    """``DigitalFilter.step`` for one order as straight-line code, generated once per order.

    The arithmetic is the transposed direct form II's, term by term in the same
    order as the loop it replaces (so the samples are the same bits); only the
    loop, its indexing and its tuple unpacking are gone.
    """
    if order == 0:
        body = ["    return self._b0 * value"]
    else:
        s = [f"s{i}" for i in range(order)]
        b = [f"b{i + 1}" for i in range(order)]
        a = [f"a{i + 1}" for i in range(order)]
        terms = [f"{b[i]} * value - {a[i]} * out + {s[i + 1]}" for i in range(order - 1)]
        terms.append(f"{b[-1]} * value - {a[-1]} * out")
        body = [f"    {', '.join(s)}, = self._state",
                f"    {', '.join(b)}, = self._num",
                f"    {', '.join(a)}, = self._den",
                "    out = self._b0 * value + s0",
                f"    self._state = [{', '.join(terms)}]",
                "    return out"]
    source = "def step(self, value):\n" + "\n".join(body) + "\n"
    namespace: dict = {}
    exec(compile(source, f"<DigitalFilter.step, order {order}>", "exec"), namespace)  # noqa: S102 - our own text
    return namespace["step"]


class DigitalFilter:
    """y[k] = G(z) x[k], transposed direct form II.

    ``step`` is straight-line code for the filter's order (:func:`_unrolled_step`), bound to the instance.

    Parameters
    ----------
    tf : DiscreteTF
        Proper transfer function (monic denominator).
    """

    def __init__(self, tf: DiscreteTF) -> None:
        self._n = tf.order
        self._set_coefficients(tf)
        self._state = [0.0] * self._n
        self.step = _unrolled_step(self._n).__get__(self)

    def _set_coefficients(self, tf: DiscreteTF) -> None:
        self.tf = tf
        self._b0 = tf.num[0]
        self._num = tuple(tf.num[1:])  # b_1 .. b_n
        self._den = tuple(tf.den[1:])  # a_1 .. a_n

    @property
    def _taps(self) -> tuple:
        """(b_i, a_i) for i = 1..n."""
        return tuple(zip(self._num, self._den))

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("step", None)  # the bound generated function is made again on unpickling
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.step = _unrolled_step(self._n).__get__(self)

    def retune(self, tf: DiscreteTF) -> None:
        """Swap the coefficients for another filter of the same order, keeping the state (gain scheduling)."""
        if tf.order != self._n:
            raise InputError(f"filter: retune needs order {self._n} (got {tf.order})")
        self._set_coefficients(tf)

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
                    acc = self._num[i] * input_value - self._den[i] * out + acc
                    state[i] = acc
        self._state = state

    def output(self) -> float:
        """Next output of a strictly proper filter, before its input is known."""
        return self._state[0] if self._n else 0.0

    def step(self, value: float) -> float:  # (replaced per instance by the unrolled code of its order)
        """Feed one input sample; return the output sample."""
        return _unrolled_step(self._n)(self, value)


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
