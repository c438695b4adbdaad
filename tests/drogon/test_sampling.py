from __future__ import annotations

import pytest
import torch

from drogon.sampling import allot_counts, allot_goals, check_latent_scale, sampling_label


def test_largest_remainder_allotment():
    p = torch.tensor(
        [
            [0.5, 0.3, 0.2, 0.0, 0.0],
            [0.33, 0.33, 0.34, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 1.0],
            [0.2, 0.2, 0.2, 0.2, 0.2],
        ]
    )
    c = allot_counts(p, 20)
    # row 2: 6.6, 6.6, 6.8 -> floors 6, 6, 6; the two left go to .8 and then the first .6
    assert c.tolist() == [[10, 6, 4, 0, 0], [7, 6, 7, 0, 0], [0, 0, 0, 0, 20], [4, 4, 4, 4, 4]]
    # k=3 over 0.45/0.35/0.2: floors 1,1,0 ; remainders .35,.05,.6 -> the third gets the last one
    assert allot_counts(torch.tensor([[0.45, 0.35, 0.2]]), 3).tolist() == [[1, 1, 1]]
    # ties go to the lower index
    assert allot_counts(torch.tensor([[0.25, 0.25, 0.25, 0.25]]), 2).tolist() == [[1, 1, 0, 0]]
    with pytest.raises(ValueError):
        allot_counts(p, 0)


def test_prob_goals_and_weights():
    p = torch.tensor([[0.5, 0.3, 0.2]])
    goals, w = allot_goals(p, 10, "prob")
    assert goals.tolist() == [[0] * 5 + [1] * 3 + [2] * 2]
    torch.testing.assert_close(w.sum(-1), torch.ones(1))
    torch.testing.assert_close(w[0, :5], torch.full((5,), 0.1))  # 0.5 shared by 5 samples
    goals, w = allot_goals(p, 4, "best")
    assert goals.tolist() == [[0, 0, 0, 0]] and w.tolist() == [[0.25] * 4]
    with pytest.raises(ValueError, match="unknown sampling mode"):
        allot_goals(p, 4, "top")


def test_goal_temperature_spreads_the_samples_and_keeps_the_weights():
    p = torch.tensor([[0.81, 0.09, 0.06, 0.04, 0.0]])
    goals, w = allot_goals(p, 10, "prob", temperature=1.0)
    assert goals.tolist() == [[0] * 8 + [1, 2]]  # 8.1, 0.9, 0.6, 0.4 -> 8, 1, 1, 0
    # T = 2: proportions sqrt(p) / sum = 0.5, 0.167, 0.136, 0.111, 0 -> 5, 2, 2, 1, 0 samples
    goals, w = allot_goals(p, 10, "prob", temperature=2.0)
    assert goals.tolist() == [[0] * 5 + [1] * 2 + [2] * 2 + [3]]
    # weights stay S_g's, shared by the samples an intention got
    torch.testing.assert_close(w[0, :5], torch.full((5,), 0.81 / 5))
    torch.testing.assert_close(w[0, 9], torch.tensor(0.04))
    torch.testing.assert_close(w.sum(-1), torch.ones(1))
    # an intention with probability 0 gets no sample at any temperature
    assert 4 not in allot_goals(p, 10, "prob", temperature=100.0)[0].tolist()[0]
    # single and best ignore it
    assert allot_goals(p, 4, "best", temperature=3.0)[0].tolist() == [[0, 0, 0, 0]]
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="goal temperature must be a positive number"):
            allot_goals(p, 10, "prob", temperature=bad)


def test_sampling_label_and_latent_scale_check():
    assert sampling_label() == "" and sampling_label(1, 1.0) == ""
    assert sampling_label(4.0) == " (T = 4)"
    assert sampling_label(latent_scale=1.5) == " (z scale 1.5)"
    assert sampling_label(2, 3) == " (T = 2, z scale 3)"
    assert check_latent_scale(2) == 2.0
    for bad in (0.0, -1.0, float("inf"), float("nan"), "2"):
        with pytest.raises(ValueError, match="latent scale must be a positive number"):
            check_latent_scale(bad)
