"""The benchmark's profile lines: the functions with the most own time, their shares and the calls."""

import numpy as np

from bbn.report import bench


def test_profile_top_names_the_heaviest_functions_with_their_shares():
    def heavy():
        return sum(float(np.sqrt(i)) for i in range(20_000))

    top, calls = bench.profile_top(heavy, k=3)
    assert 1 <= len(top) <= 3 and calls > 20_000
    shares = [share for _, share in top]
    assert shares == sorted(shares, reverse=True) and 0 < sum(shares) <= 1.0 + 1e-9
    assert all(isinstance(name, str) and name for name, _ in top)


def test_profile_line_counts_calls_per_step():
    line = bench._profile_line(lambda: [abs(-i) for i in range(1000)], steps=10)
    assert line.startswith("profile: ") and "Python calls per step" in line
