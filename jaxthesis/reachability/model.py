"""The two encoders phi and psi and their cosine similarity (section 3.4.2, eq. 3.10-3.13).

phi embeds a state in its role as the preceding state Y (an outgoing vertex), psi as the
subsequent state X (an incoming vertex); the score is f(x, y) = s(psi(x), phi(y)) / tau with the
cosine similarity s of eq. (3.11). The symmetric variant (eq. 3.13) uses phi for both roles.

Why a temperature tau: a cosine lies in [-1, 1], but the Bayes-optimal score of eq. (3.14),
log P(x|y) / (K P_n(x)), spans several nats (about 4 on Four Rooms at C = 1, and -inf where
x is unreachable). With tau = 1 (the dissertation's plain cosine) the logits cannot reach the
optimum, the classifier saturates and the score's ranking degrades; tau < 1 (fixed or learned)
widens the logit range to [-1/tau, 1/tau]. The distance d_r and the figures always use the
plain cosine s, whatever tau is.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp


class Encoder(nn.Module):
    """A ReLU MLP from a state's input features (its normalised (row, col) by default) to
    R^features.

    Attributes:
        hidden: width of each hidden layer.
        layers: number of hidden layers ("2-layer MLP", section 3.8).
        features: embedding size (64 in section 3.8).
    """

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
    """phi and psi (or phi alone when ``symmetric``), returning unit-norm embeddings.

    Attributes:
        hidden, layers, features: as in :class:`Encoder`.
        symmetric: use the single encoder of eq. (3.13).
    """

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
