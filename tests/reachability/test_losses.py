import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxthesis.reachability.losses import binary_nce_loss, classifier_accuracy
from jaxthesis.reachability.model import ReachabilityEncoders, similarity_matrix

loss = jax.jit(binary_nce_loss)


def test_hand_computed_values():
    # f = 0 everywhere: -(log 1/2 + 1 * log 1/2) = 2 log 2
    assert loss(jnp.zeros(3), jnp.zeros((3, 2)), 1.0) == pytest.approx(2 * np.log(2), rel=1e-6)
    # f+ = log 3: sigma = 3/4; f- = -log 3: 1 - sigma = 3/4; K = 2:
    # -(log 3/4 + 2 log 3/4) = -3 log 0.75
    value = loss(jnp.full(2, np.log(3.0)), jnp.full((2, 1), -np.log(3.0)), 2.0)
    assert value == pytest.approx(-3 * np.log(0.75), rel=1e-6)
    # means over the batch: f+ in {0, log 3}, no negatives' weight (K -> 0)
    value = loss(jnp.array([0.0, np.log(3.0)]), jnp.zeros((2, 1)), 1e-9)
    assert value == pytest.approx(-(np.log(0.5) + np.log(0.75)) / 2, rel=1e-5)


def test_minimiser_is_the_bayes_optimal_log_ratio():
    """Eq. (3.7): minimising the expected loss over a free score gives log p / (K q)."""
    p = jnp.array([0.6, 0.3, 0.1])  # P(X | Y = y)
    q = jnp.array([0.2, 0.5, 0.3])  # P_n(X)
    K = 2.0

    def expected(f):
        return -(jnp.sum(p * jax.nn.log_sigmoid(f)) + K * jnp.sum(q * jax.nn.log_sigmoid(-f)))

    opt = optax.adam(0.05)

    def step(carry, _):
        f, state = carry
        updates, state = opt.update(jax.grad(expected)(f), state)
        return (optax.apply_updates(f, updates), state), None

    f = jnp.zeros(3)
    (f, _), _ = jax.jit(lambda c: jax.lax.scan(step, c, None, length=3000))((f, opt.init(f)))
    np.testing.assert_allclose(f, np.log(p / (K * q)), atol=1e-3)


def test_accuracy_at_the_bayes_threshold():
    acc = classifier_accuracy(jnp.array([1.0, -1.0]), jnp.array([[-1.0], [-2.0]]), 1.0)
    assert acc == pytest.approx(0.75)  # (1/2 + 1 * 1) / 2


def test_two_encoders_are_asymmetric_and_one_is_symmetric():
    coords = jax.random.uniform(jax.random.PRNGKey(0), (7, 2))
    for symmetric in (False, True):
        model = ReachabilityEncoders(hidden=16, layers=2, features=8, symmetric=symmetric)
        params = model.init(jax.random.PRNGKey(1), coords)
        phi, psi = model.apply(params, coords)
        np.testing.assert_allclose(jnp.linalg.norm(phi, axis=1), 1.0, rtol=1e-5)
        sim = similarity_matrix(phi, psi)
        assert np.allclose(sim, sim.T, atol=1e-6) == symmetric
