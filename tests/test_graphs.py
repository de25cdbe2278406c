from __future__ import annotations

import numpy as np
import pytest

from control.graphs import henneberg_formation
from control.ppc import rigidity_matrix_dense


@pytest.mark.parametrize("n", [4, 5, 12, 40])
def test_henneberg_formations_are_minimally_and_infinitesimally_rigid(n: int) -> None:
    p, e = henneberg_formation(n, seed=n)
    assert len(e) == 3 * n - 6
    assert len({tuple(sorted(x)) for x in e.tolist()}) == len(e)
    assert np.linalg.matrix_rank(rigidity_matrix_dense(p, e[:, 0], e[:, 1])) == 3 * n - 6


def test_too_small_team_is_refused() -> None:
    with pytest.raises(ValueError, match="at least 4"):
        henneberg_formation(3)
