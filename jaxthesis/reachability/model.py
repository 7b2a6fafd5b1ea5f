"""The two encoders phi and psi and their cosine similarity (section 3.4.2, eq. 3.10-3.13).

f(x, y) = s(psi(x), phi(y)) / tau with s the cosine of eq. (3.11); the symmetric variant (eq. 3.13)
uses phi for both. Why tau: a cosine lies in [-1, 1] but eq. (3.14)'s optimum spans several
nats, so tau = 1 saturates; d_r and the figures always use the plain cosine.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp


class Encoder(nn.Module):
    """A ReLU MLP (``layers`` x ``hidden``, section 3.8) from a state's features to R^features."""

    hidden: int = 256
    layers: int = 2
    features: int = 64

    @nn.compact
    def __call__(self, inputs: jax.Array) -> jax.Array:  # [S, D] -> [S, features]
        h = inputs
        for _ in range(self.layers):
            h = nn.relu(nn.Dense(self.hidden)(h))
        return nn.Dense(self.features)(h)


class ReachabilityEncoders(nn.Module):
    """phi and psi (phi alone when ``symmetric``, eq. 3.13), unit-norm embeddings."""

    hidden: int = 256
    layers: int = 2
    features: int = 64
    symmetric: bool = False

    @nn.compact
    def __call__(self, inputs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """[S, D] -> (phi, psi), each [S, features] with unit rows."""
        phi = Encoder(self.hidden, self.layers, self.features, name="phi")(inputs)
        psi = phi if self.symmetric else Encoder(self.hidden, self.layers, self.features,
                                                 name="psi")(inputs)
        return normalize(phi), normalize(psi)


def normalize(z: jax.Array) -> jax.Array:
    """Rows scaled to unit l2 norm (eq. 3.11), safe at zero."""
    return z / jnp.sqrt(jnp.sum(z * z, axis=-1, keepdims=True) + 1e-12)


def similarity_matrix(phi: jax.Array, psi: jax.Array) -> jax.Array:
    """[S, S] s(phi(y), psi(x)) indexed [y, x] (eq. 3.11)."""
    return phi @ psi.T
