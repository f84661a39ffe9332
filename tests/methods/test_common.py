"""The shape-invariant random draws that let HiSSD and ODIS train on length buckets."""

import jax
import jax.numpy as jnp
import numpy as np

from hissd.methods.common import per_step_gumbel, uniform_true_cells


def test_true_cells_are_the_same_cells_whatever_the_trailing_padding():
    rng = np.random.default_rng(0)
    alive = rng.random((3, 6, 4)) < 0.6  # [B, H, K]
    alive[:, 4:] = False  # the episodes end at step 4: steps 4-5 are padding
    key = jax.random.PRNGKey(1)
    full = np.asarray(uniform_true_cells(key, jnp.asarray(alive), 500))
    cut = np.asarray(uniform_true_cells(key, jnp.asarray(alive[:, :4]), 500))
    # as (b, h, k) cells, not flat indices: those shift with the horizon
    np.testing.assert_array_equal(np.stack(np.unravel_index(full, alive.shape)),
                                  np.stack(np.unravel_index(cut, alive[:, :4].shape)))  # fmt: skip
    assert alive.reshape(-1)[full].all()  # only true cells are drawn
    # uniform over them: 500 draws from 30-odd cells reach every one
    assert len(set(full.tolist())) == alive.sum()


def test_true_cells_are_drawn_uniformly():
    alive = jnp.zeros((2, 5, 3), bool).at[0, 1, 2].set(True).at[1, 3, 0].set(True)
    drawn = np.asarray(uniform_true_cells(jax.random.PRNGKey(0), alive, 20_000))
    first = np.ravel_multi_index((0, 1, 2), alive.shape)
    second = np.ravel_multi_index((1, 3, 0), alive.shape)
    assert set(drawn.tolist()) == {first, second}
    assert abs((drawn == first).mean() - 0.5) < 0.02


def test_per_step_gumbel_noise_of_a_step_does_not_depend_on_the_horizon():
    key = jax.random.PRNGKey(2)
    full = per_step_gumbel(key, (3, 10, 4, 5))
    cut = per_step_gumbel(key, (3, 6, 4, 5))
    np.testing.assert_array_equal(full[:, :6], cut)
    assert full.shape == (3, 10, 4, 5)
    # standard Gumbel: mean Euler-Mascheroni 0.5772, variance pi^2 / 6
    big = np.asarray(per_step_gumbel(key, (400, 50, 5)))
    assert abs(big.mean() - 0.5772) < 0.02 and abs(big.var() - np.pi**2 / 6) < 0.05
    assert not np.allclose(big[:, 0], big[:, 1])  # steps get different noise
