"""The implicit decoder g(x, z) of Stage I (DESIGN §4.2).

A SALD-style MLP on the concatenation (x, z): ``depth`` hidden layers of ``width``
units, one skip connection that re-concatenates the input at ``skip_layer`` (the
layer before it outputs ``width - dim_in`` units, the concatenation is divided by
sqrt 2), Softplus(beta=100) activations, weight normalisation, and the geometric
initialisation of SAL so that g starts as the signed distance of a sphere of radius
``init_radius`` (with the output layer refit by ridge least squares to that SDF, see
:meth:`Decoder._calibrate_output`).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from genanalysis.config import ModelConfig
from genanalysis.errors import ConfigError


class Decoder(nn.Module):
    """g(x, z): R^3 x R^q -> R.

    Parameters
    ----------
    latent_size : int
        q, the size of the codes z.
    width : int
        Units per hidden layer.
    depth : int
        Number of hidden layers (>= 2); an output layer of one unit follows them.
    skip_layer : int or None
        Index (1 .. depth-1) of the hidden layer whose input is ``cat(h, x, z)/sqrt 2``;
        None: ``depth // 2``.
    softplus_beta : float
        beta of the Softplus activations.
    init_radius : float
        r of the geometric initialisation: g(x, 0) ~ |x| - r at the start.
    weight_norm : bool
        Reparametrise every linear layer with weight normalisation.
    """

    def __init__(self, latent_size: int, width: int = 192, depth: int = 5, skip_layer: int | None = None,
                 softplus_beta: float = 100.0, init_radius: float = 0.5, weight_norm: bool = True):
        super().__init__()
        if depth < 2:
            raise ConfigError(f"'model.depth' must be at least 2, got {depth}")
        skip = depth // 2 if skip_layer is None else skip_layer
        if not 1 <= skip <= depth - 1:
            raise ConfigError(f"'model.skip_layer' must be in 1..{depth - 1}, got {skip_layer}")
        dim_in = 3 + latent_size
        if width <= dim_in:
            raise ConfigError(f"'model.width' ({width}) must exceed 3 + latent_size ({dim_in}) for the skip layer")
        self.skip_layer = skip
        self.dim_in = dim_in
        layers = []
        for i in range(depth):
            fan_in = dim_in if i == 0 else width
            fan_out = width - dim_in if i + 1 == skip else width
            layers.append(nn.Linear(fan_in, fan_out))
        out = nn.Linear(width, 1)
        with torch.no_grad():  # SAL geometric initialisation
            for lin in layers:
                nn.init.normal_(lin.weight, 0.0, math.sqrt(2.0) / math.sqrt(lin.out_features))
                nn.init.zeros_(lin.bias)
            nn.init.normal_(out.weight, math.sqrt(math.pi) / math.sqrt(width), 1e-4)
            nn.init.constant_(out.bias, -init_radius)
        self.latent_size = latent_size
        self.layers = nn.ModuleList(layers)
        self.out = out
        self.activation = nn.Softplus(beta=softplus_beta)
        self._calibrate_output(init_radius)
        if weight_norm:
            wn = nn.utils.parametrizations.weight_norm
            layers = [wn(lin) for lin in layers]
            out = wn(out)
            self.layers = nn.ModuleList(layers)
            self.out = out

    @torch.no_grad()
    def _calibrate_output(self, radius: float, num_points: int = 8192, ridge: float = 1e-3) -> None:
        """Refit the output layer so that g(x, 0) ~ |x| - r on the cube [-1, 1]^3.

        The SAL initialisation gives |x| - r only in the infinite-width limit; at
        finite width, and with Softplus(beta) adding log(2)/beta per unit, g(x, 0)
        is off by ~0.1-0.2. Ridge least squares on the last layer's features (ridge
        ``ridge * num_points`` towards the SAL weights) removes most of that error.
        Points come from the global torch RNG, like the other initialisers.
        """
        x = torch.rand(num_points, 3) * 2 - 1
        feats = self._features(x, torch.zeros(self.latent_size)).double()
        feats = torch.cat([feats, torch.ones(num_points, 1, dtype=feats.dtype)], dim=1)
        target = (x.norm(dim=1) - radius).double()
        w0 = torch.cat([self.out.weight[0], self.out.bias]).double()
        lam = ridge * num_points
        system = feats.T @ feats + lam * torch.eye(feats.shape[1], dtype=feats.dtype)
        sol = torch.linalg.solve(system, feats.T @ target + lam * w0)
        self.out.weight.copy_(sol[:-1, None].T.to(self.out.weight.dtype))
        self.out.bias.copy_(sol[-1:].to(self.out.bias.dtype))

    def _features(self, x: Tensor, z: Tensor) -> Tensor:
        batch = torch.broadcast_shapes(x.shape[:-1], z.shape[:-1])
        inp = torch.cat([x.expand(*batch, 3), z.expand(*batch, self.latent_size)], dim=-1)
        h = inp
        for i, lin in enumerate(self.layers):
            if i == self.skip_layer:
                h = torch.cat([h, inp], dim=-1) / math.sqrt(2.0)
            h = self.activation(lin(h))
        return h

    @classmethod
    def from_config(cls, cfg: ModelConfig) -> "Decoder":
        """Build the decoder a :class:`ModelConfig` describes."""
        return cls(cfg.latent_size, cfg.width, cfg.depth, cfg.skip_layer, cfg.softplus_beta,
                   cfg.init_radius, cfg.weight_norm)

    def forward(self, x: Tensor, z: Tensor) -> Tensor:
        """Signed distance values.

        Parameters
        ----------
        x : (..., 3) float tensor
            Points in the normalised frame.
        z : (q,) or (..., q) float tensor
            One code for all points, or one per point (broadcast against x).

        Returns
        -------
        (...) tensor of the dtype and device of x.
        """
        if x.shape[-1] != 3:
            raise ValueError(f"x must have shape (..., 3), got {tuple(x.shape)}")
        if z.shape[-1] != self.latent_size:
            raise ValueError(f"z must have {self.latent_size} entries in its last axis, got {tuple(z.shape)}")
        return self.out(self._features(x, z)).squeeze(-1)
