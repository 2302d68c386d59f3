"""The PEN <-> ORCA mapping (PERSONALITY.md) and the representative grid."""

import numpy as np
import pytest
from personality_estimator import personality as pm


def test_named_categories_have_the_documented_pen():
    np.testing.assert_allclose(pm.category_pen("aggressive"), [0.29, 0.40, -0.21], atol=0.01)
    np.testing.assert_allclose(pm.category_pen("shy"), [-0.31, -0.40, 0.25], atol=0.01)
    np.testing.assert_allclose(pm.category_pen("normal"), [0.0, 0.0, 0.0], atol=1e-12)


def test_pen_to_parameters_and_back_is_exact_inside_the_box():
    rng = np.random.default_rng(0)
    pens = pm.sample_prior_pen(200, rng) * 0.3
    exact = 0
    for pen in pens:
        e = pm.express(pen)
        if not e.clipped:
            exact += 1
            np.testing.assert_allclose(e.pen_expressed, pen, atol=1e-12)
            np.testing.assert_allclose(pm.parameters_to_pen(pm.pen_to_parameters(pen)), pen, atol=1e-12)
    assert exact > 20  # the test really exercised the in-box case


def test_clipping_is_recorded_and_expressed_pen_differs():
    e = pm.express(np.array([1.0, 0.0, 0.0]))  # pinv maps this far out of the box (ND 174 m, MN 531)
    assert "neighbor_dist_m" in e.clipped and "max_neighbors" in e.clipped
    assert np.all(e.parameters >= pm.PARAMETER_MIN) and np.all(e.parameters <= pm.PARAMETER_MAX)
    np.testing.assert_allclose(e.pen_requested, [1.0, 0.0, 0.0])
    assert np.linalg.norm(e.pen_expressed - e.pen_requested) > 0.5
    np.testing.assert_allclose(e.pen_expressed, pm.parameters_to_pen(e.parameters))


def test_max_neighbors_is_an_integer_at_least_one():
    e = pm.express(pm.parameters_to_pen(np.array([15.0, 1.2, 30.0, 0.8, 1.4])))
    assert e.max_neighbors >= 1 and isinstance(e.max_neighbors, int)
    assert pm.express(np.array([-0.3, -0.2, 0.0])).max_neighbors == 1  # clipped at the box's floor


def test_prior_samples_are_valid_agents_that_express_their_pen():
    pens = pm.sample_prior_pen(500, np.random.default_rng(4))
    for pen in pens[:50]:
        e = pm.express(pen)
        assert not e.clipped
        np.testing.assert_allclose(e.pen_expressed, pen, atol=1e-12)
    assert pens.std(axis=0).min() > 0.2  # a spread-out prior, not a point


def test_categories_walk_with_their_pseudo_inverse_parameters():
    aggressive = pm.express(pm.category_pen("aggressive"))
    assert not aggressive.clipped
    np.testing.assert_allclose(aggressive.parameters[[3, 4]], [0.61, 1.56], atol=0.01)  # small and fast
    shy = pm.express(pm.category_pen("shy"))
    np.testing.assert_allclose(shy.parameters[[3, 4]], [1.10, 1.25], atol=0.01)         # wide and slow


def test_bad_pen_and_out_of_box_parameters_raise():
    with pytest.raises(pm.PersonalityError, match="finite"):
        pm.express(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(pm.PersonalityError, match="unknown category"):
        pm.category_pen("grumpy")


def test_classify_picks_the_nearest_category():
    labels = pm.classify(pm.category_grid() + 0.01)
    assert labels.tolist() == [0, 1, 2]


def test_representative_grid_is_deterministic_and_covers_the_prior():
    g1, g2 = pm.representative_grid(27, seed=3), pm.representative_grid(27, seed=3)
    np.testing.assert_array_equal(g1, g2)
    assert g1.shape == (27, 3)
    samples = pm.sample_prior_pen(5000, np.random.default_rng(1))
    nearest = np.linalg.norm(samples[:, None] - g1[None], axis=-1).min(axis=1)
    spread = np.linalg.norm(samples - samples.mean(0), axis=1).mean()
    assert nearest.mean() < 0.3 * spread
    with pytest.raises(pm.PersonalityError):
        pm.representative_grid(0)


def test_the_module_functions_are_the_papers_space():
    pen = np.array([0.1, -0.2, 0.05])
    np.testing.assert_array_equal(pm.express(pen).parameters, pm.PAPER_SPACE.express(pen).parameters)
    np.testing.assert_array_equal(pm.representative_grid(9, 1), pm.PAPER_SPACE.representative_grid(9, 1))


def test_the_walkers_space_refits_speed_horizon_and_radius_to_real_walking():
    walkers, paper = pm.parameter_space("walkers"), pm.PAPER_SPACE
    assert walkers.express(pm.category_pen("normal")).parameters[4] == pytest.approx(1.3)   # the average walker
    shy, aggressive = (walkers.express(pm.category_pen(c)).parameters[4] for c in ("shy", "aggressive"))
    assert 0.9 < shy < 1.3 < aggressive < 1.7
    shy_walker, shy_paper = walkers.express(pm.category_pen("shy")), paper.express(pm.category_pen("shy"))
    np.testing.assert_array_equal(shy_walker.parameters[:2], shy_paper.parameters[:2])   # neighbour distance, count
    assert 1.0 <= shy_walker.parameters[2] <= 5.0 < shy_paper.parameters[2]               # seconds ahead, not 30
    assert 0.3 <= shy_walker.parameters[3] <= 0.6 < shy_paper.parameters[3]               # a body and a little space
    speeds = np.array([walkers.express(p).parameters[4] for p in walkers.sample_prior_pen(2000, np.random.default_rng(2))])
    assert speeds.min() < 0.7 and speeds.max() > 1.9        # slow and fast walkers are in the prior
    assert np.all((speeds >= 0.5) & (speeds <= 2.1))
    # the box keeps the paper's width in normalised units, so the PEN prior's spread stays
    spread = [s.sample_prior_pen(4000, np.random.default_rng(3)).std(axis=0) for s in (walkers, paper)]
    np.testing.assert_allclose(spread[0], spread[1], rtol=0.1)


def test_an_unknown_space_is_named_in_the_error():
    with pytest.raises(pm.PersonalityError, match="unknown personality space 'martian'"):
        pm.parameter_space("martian")
