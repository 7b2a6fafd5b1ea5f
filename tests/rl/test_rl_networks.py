"""The policy and value networks and the two distributions against numpy/scipy references."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import special, stats

from jaxthesis.rl.networks import Categorical, DiagGaussian, make_networks, normc_init


@pytest.fixture(scope="module")
def categorical_fns():
    dist = Categorical(4)
    return dist, jax.jit(dist.log_prob), jax.jit(dist.entropy), jax.jit(dist.kl)


@pytest.fixture(scope="module")
def gaussian_fns():
    dist = DiagGaussian(3)
    return dist, jax.jit(dist.log_prob), jax.jit(dist.entropy), jax.jit(dist.kl)


def test_categorical_against_scipy(categorical_fns):
    dist, log_prob, entropy, kl = categorical_fns
    rng = np.random.default_rng(0)
    old, new = rng.normal(size=(2, 5, 4)) * 2
    actions = rng.integers(0, 4, size=5)
    p_old, p_new = special.softmax(old, axis=-1), special.softmax(new, axis=-1)
    np.testing.assert_allclose(log_prob(jnp.asarray(old, jnp.float32), jnp.asarray(actions)),
                               np.log(p_old[np.arange(5), actions]), rtol=1e-5)
    np.testing.assert_allclose(entropy(jnp.asarray(old, jnp.float32)),
                               stats.entropy(p_old, axis=-1), rtol=1e-5)
    # scipy.stats.entropy(p, q) is KL(p || q).
    np.testing.assert_allclose(kl(jnp.asarray(old, jnp.float32), jnp.asarray(new, jnp.float32)),
                               stats.entropy(p_old, p_new, axis=-1), rtol=1e-4)
    np.testing.assert_allclose(kl(jnp.asarray(old, jnp.float32), jnp.asarray(old, jnp.float32)),
                               np.zeros(5), atol=1e-6)


def test_categorical_hand_case(categorical_fns):
    # logits log([0.5, 0.25, 0.25, 0]) vs uniform: KL = 0.5 log 2 + 2 * 0.25 log 1 = 0.346574;
    # entropy of [0.5, 0.25, 0.25] = 0.5 log 2 + 0.5 log 4 = 1.5 log 2 = 1.039721.
    _, _, entropy, kl = categorical_fns
    old = jnp.log(jnp.array([0.5, 0.25, 0.25, 1e-30]))
    np.testing.assert_allclose(kl(old, jnp.zeros(4)), 0.5 * np.log(2), rtol=1e-5)
    np.testing.assert_allclose(entropy(old), 1.5 * np.log(2), rtol=1e-5)


def test_categorical_samples_follow_probs(categorical_fns):
    dist = categorical_fns[0]
    logits = jnp.log(jnp.array([0.1, 0.2, 0.3, 0.4]))
    samples = jax.jit(lambda k: dist.sample(k, jnp.broadcast_to(logits, (20000, 4))))(
        jax.random.PRNGKey(0))
    assert samples.dtype == jnp.int32
    np.testing.assert_allclose(np.bincount(np.asarray(samples), minlength=4) / 20000,
                               [0.1, 0.2, 0.3, 0.4], atol=0.015)


def _gaussian_params(rng, n, a):
    mean, log_std = rng.normal(size=(n, a)), rng.normal(size=(n, a)) * 0.5
    return mean, log_std, jnp.asarray(np.concatenate([mean, log_std], -1), jnp.float32)


def test_gaussian_against_scipy(gaussian_fns):
    dist, log_prob, entropy, kl = gaussian_fns
    rng = np.random.default_rng(1)
    m0, s0, p0 = _gaussian_params(rng, 4, 3)
    m1, s1, p1 = _gaussian_params(rng, 4, 3)
    actions = rng.normal(size=(4, 3))
    for i in range(4):
        cov0, cov1 = np.diag(np.exp(2 * s0[i])), np.diag(np.exp(2 * s1[i]))
        ref = stats.multivariate_normal(m0[i], cov0)
        np.testing.assert_allclose(log_prob(p0[i], jnp.asarray(actions[i], jnp.float32)),
                                   ref.logpdf(actions[i]), rtol=1e-5)
        np.testing.assert_allclose(entropy(p0[i]), ref.entropy(), rtol=1e-5)
        # The full-covariance formula: KL(N0 || N1) = 0.5 [tr(S1^-1 S0) + (m1 - m0)^T S1^-1
        # (m1 - m0) - k + ln(det S1 / det S0)].
        inv1 = np.linalg.inv(cov1)
        diff = m1[i] - m0[i]
        want = 0.5 * (np.trace(inv1 @ cov0) + diff @ inv1 @ diff - 3
                      + np.log(np.linalg.det(cov1) / np.linalg.det(cov0)))
        np.testing.assert_allclose(kl(p0[i], p1[i]), want, rtol=1e-4)
    # Batched calls agree with the per-row ones.
    assert log_prob(p0, jnp.asarray(actions, jnp.float32)).shape == (4,)
    assert kl(p0, p1).shape == (4,)


def test_gaussian_kl_monte_carlo(gaussian_fns):
    # E_{a ~ N0}[log N0(a) - log N1(a)] by sampling, against the closed form.
    dist, log_prob, _, kl = gaussian_fns
    rng = np.random.default_rng(2)
    _, _, p0 = _gaussian_params(rng, 1, 3)
    _, _, p1 = _gaussian_params(rng, 1, 3)
    a = dist.sample(jax.random.PRNGKey(0), jnp.broadcast_to(p0[0], (200_000, 6)))
    estimate = jnp.mean(log_prob(jnp.broadcast_to(p0[0], (200_000, 6)), a)
                        - log_prob(jnp.broadcast_to(p1[0], (200_000, 6)), a))
    np.testing.assert_allclose(estimate, kl(p0[0], p1[0]), rtol=0.03, atol=0.01)


def test_networks_shapes_and_separation():
    nets = make_networks(3, discrete=True)
    params = jax.jit(nets.init, static_argnums=1)(jax.random.PRNGKey(0), 5)
    # Appendix A.2.2: 2 x 512 tanh per network, no shared layers, a linear output.
    policy_kernels = [v["kernel"].shape for v in params["policy"]["params"]["mlp"].values()]
    value_kernels = [v["kernel"].shape for v in params["value"]["params"]["mlp"].values()]
    assert policy_kernels == [(5, 512), (512, 512), (512, 3)]
    assert value_kernels == [(5, 512), (512, 512), (512, 1)]
    obs = jax.random.normal(jax.random.PRNGKey(1), (7, 5))
    logits, values = jax.jit(lambda p, o: (nets.dist_params(p, o), nets.values(p, o)))(params, obs)
    assert logits.shape == (7, 3) and values.shape == (7,)
    # RLlib's normc init: each output unit's incoming weights have norm 1 (hidden) or 0.01.
    out = params["policy"]["params"]["mlp"]["Dense_2"]["kernel"]
    np.testing.assert_allclose(jnp.linalg.norm(out, axis=0), 0.01, rtol=1e-5)
    hidden = params["value"]["params"]["mlp"]["Dense_0"]["kernel"]
    np.testing.assert_allclose(jnp.linalg.norm(hidden, axis=0), 1.0, rtol=1e-5)
    # The initial policy is nearly uniform: logits within a few hundredths of each other.
    assert float(jnp.max(jnp.abs(logits))) < 0.1


def test_gaussian_policy_has_state_independent_log_std():
    nets = make_networks(2, discrete=False, hidden_sizes=(8, 8), init_log_std=-0.5)
    params = jax.jit(nets.init, static_argnums=1)(jax.random.PRNGKey(0), 3)
    np.testing.assert_allclose(params["policy"]["params"]["log_std"], [-0.5, -0.5])
    out = jax.jit(nets.dist_params)(params, jax.random.normal(jax.random.PRNGKey(1), (4, 3)))
    assert out.shape == (4, 4)
    np.testing.assert_allclose(out[:, 2:], -0.5)  # the same log-std for every state


def test_normc_init_columns():
    w = normc_init(2.0)(jax.random.PRNGKey(0), (10, 4))
    np.testing.assert_allclose(jnp.linalg.norm(w, axis=0), 2.0, rtol=1e-5)
