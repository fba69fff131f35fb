"""The array and callable types the auction's modules share."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray: TypeAlias = NDArray[np.float64]
IntArray: TypeAlias = NDArray[np.intp]
BoolArray: TypeAlias = NDArray[np.bool_]

SlopeFn = Callable[[FloatArray], ArrayLike]
"""`slope_magnitude(points (k, 2)) -> (k,)`: |grad mu_e| of the terrain map (paper Eq. 9-11)."""

UcbFn = Callable[[IntArray], ArrayLike]
"""`belief_ucb(candidate indices (k,)) -> (k,)`: mu_b + alpha_b sigma_b at those candidates."""

UcbSource: TypeAlias = "ArrayLike | UcbFn"
"""The belief UCB at the candidates: an array (T,) or a function of candidate indices."""
