"""A CasADi Function called on numpy vectors in place, through a `FunctionBuffer`.

`Function.__call__` turns every input into a DM and every output back; on the MPC's small
functions that costs more than the evaluation (measured on a pair block's cost terms: 180 us a
call through DM, 46 us through a buffer, the same numbers).

A solver needs more care, because it has state. CasADi keeps a function's state in memory
objects: `Function.__call__` always uses the first one, and a `FunctionBuffer` checks out a free
one (the one released last) or, when none is free, a new one, initialised as a new function's
first, and releases it when it is dropped. FATROP's state from one solve to the next lives
there. A buffer also owns the work vector of its calls, and a solve's result depends on what
that vector held before (measured on windy: one buffer kept for every solve gives plans that
differ in the last digit from step 197; `Function.__call__` zeroes a new work vector each call).
So a solver is called through a new buffer each time (`work_per_call`): it checks out the
memory the previous call released (the same state as `Function.__call__` carries) with a zeroed
work vector, and the plans are `Function.__call__`'s to the bit. `hold` keeps the memory of the
last call taken, so that the next call starts from a new one: a fresh solver state without
loading the solver again (`BlockNLP.renew`).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

__all__ = ["BufferedCall"]


class BufferedCall:
    """`fn` on numpy arrays: dense vector inputs, vector outputs (dense, as `np.asarray` of
    CasADi's DM gives them, structural zeros included). Calls come from one thread."""

    def __init__(self, fn: ca.Function, *, work_per_call: bool = False) -> None:
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise ValueError(f"{fn.name()}: input {fn.name_in(i)} is not dense")
        for i in range(fn.n_out()):
            if not fn.sparsity_out(i).is_vector() and fn.numel_out(i) > 0:
                raise ValueError(f"{fn.name()}: output {fn.name_out(i)} is not a vector")
        self._fn = fn
        self._work_per_call = work_per_call
        self._buffer = None if work_per_call else ca.FunctionBuffer(fn)
        self._held: list[ca.FunctionBuffer] = []
        self._stats: dict[str, Any] | RuntimeError = {}
        self._sizes_in = tuple(int(fn.numel_in(i)) for i in range(fn.n_in()))
        self._outs = tuple(
            (int(fn.numel_out(i)), int(fn.nnz_out(i)),
             None if fn.sparsity_out(i).is_dense() else np.array(fn.sparsity_out(i).find()))
            for i in range(fn.n_out()))

    def __call__(self, *args: Any) -> list[np.ndarray]:
        """Every output, as a new 1-D array; raises RuntimeError when the evaluation fails,
        as `Function.__call__` does, and ValueError for inputs of the wrong size (which the
        function would read past)."""
        arrays = [np.ascontiguousarray(a, dtype=float).ravel() for a in args]
        if tuple(a.size for a in arrays) != self._sizes_in:
            raise ValueError(f"{self._fn.name()}: input sizes {[a.size for a in arrays]}, "
                             f"expected {list(self._sizes_in)}")
        raw = [np.empty(nnz) for _, nnz, _ in self._outs]
        # Any: CasADi's stubs ask for a size, which its SWIG wrapper takes from the buffer
        buf: Any = self._buffer if self._buffer is not None else ca.FunctionBuffer(self._fn)
        for i, a in enumerate(arrays):
            buf.set_arg(i, a)
        for i, r in enumerate(raw):
            buf.set_res(i, r)
        buf._eval()  # the arrays above stay referenced until here: the buffer holds pointers
        if self._buffer is None:  # read now: this call's buffer and its stats go with it
            try:
                self._stats = buf.stats()
            except RuntimeError as exc:  # sqpmethod (3.8) cannot report a status its QP lacks
                self._stats = exc
        if buf.ret() != 0:
            raise RuntimeError(f"Evaluation failed ({self._fn.name()}, flag {buf.ret()})")
        return [r if nz is None else _scatter(r, numel, nz)
                for r, (numel, _, nz) in zip(raw, self._outs, strict=True)]

    def stats(self) -> dict[str, Any]:
        """The statistics of the last evaluation (a solver's status, iterations); raises the
        RuntimeError CasADi raised when it had none."""
        if self._buffer is not None:  # a kept buffer keeps its last call's stats
            kept: dict[str, Any] = self._buffer.stats()
            return kept
        if isinstance(self._stats, RuntimeError):
            raise self._stats
        return self._stats

    @property
    def held(self) -> int:
        """Memories `hold` keeps taken."""
        return len(self._held)

    def hold(self) -> None:
        """Keep the memory the last call used (its state) out of use: the next call starts in a
        new memory, as a new function's first call does. Only with `work_per_call`."""
        if not self._work_per_call:
            raise ValueError("hold: a buffer kept across calls has one memory")
        self._held.append(ca.FunctionBuffer(self._fn))  # checks out the memory released last


def _scatter(values: np.ndarray, numel: int, where: np.ndarray) -> np.ndarray:
    out = np.zeros(numel)
    out[where.astype(np.int64)] = values
    return out
