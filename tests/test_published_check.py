"""Published elites simulated under frontiers2020 land near where the paper put them.

The stored descriptors are means of 5 noisy simulations, selected by MAP-Elites, so exact cell
recovery is rare on the 0.01-wide network axis; the test bounds what the noise allows
(see docs/published_check.md for the full 2742-elite run and the explanation of the shift).
"""

from repertoires.published_check import check_published


def test_published_elites_return_near_their_cells():
    r = check_published(n=300, evals=5, seed=7)
    assert r["elites"] == 300 and r["halted_simulations"] < 30
    corr = r["correlation"]
    assert corr["exploration"] > 0.88 and corr["network"] > 0.88 and corr["localization"] > 0.8
    mad = r["mean_abs_difference"]
    assert all(v < 0.08 for v in mad.values()), mad
    same = r["same_bin_per_descriptor"]
    assert same["exploration"] > 0.4 and same["localization"] > 0.3 and same["network"] > 0.03
    # selection bias: elites at the top of the filled range come back lower, those at the bottom
    # (where the range is not bounded by the descriptor's minimum) come back higher
    for name in ("exploration", "network", "localization"):
        q = r["shift_by_quintile"][name]
        assert q[-1]["shift"] < -0.02 and q[-1]["shift"] < q[0]["shift"]
    assert r["shift_by_quintile"]["localization"][0]["shift"] > 0.0
