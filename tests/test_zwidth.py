"""Z-width on the one-axis rig of E1: a virtual wall K, B sampled at T = 1 ms with a
zero-order hold on a yaw joint with physical damping b is passive iff b > K T / 2 + |B|
(Colgate and Schenkel); the bench's boundary is within 10 % of that line."""

from __future__ import annotations

import pytest

from telesar.experiments.zwidth import YawRig, colgate_line


@pytest.mark.parametrize(("K", "B"), [(1000.0, 0.0), (1000.0, 0.3), (300.0, -0.1)])
def test_bench_finds_the_colgate_line(K: float, B: float) -> None:
    rig = YawRig()
    line = colgate_line(K, B)
    b_star = rig.boundary(K, B, iterations=10)
    assert abs(b_star - line) <= 0.10 * line, (b_star, line)
    # Either side of the line: the wall returns energy below it, absorbs above it.
    assert rig.mean_power(K, B, 0.8 * line, "triangle" if B >= 0 else "slow") < 0
    assert rig.mean_power(K, B, 1.2 * line, "triangle") > 0 and rig.mean_power(K, B, 1.2 * line, "slow") > 0
