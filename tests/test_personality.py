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
