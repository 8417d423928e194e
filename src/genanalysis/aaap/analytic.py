"""Analytic SDF families with known deformations, for checking the AAAP operator.

The two-box family (paper figure "AAAP:Corres", DESIGN §9): two rounded boxes moved
by independent affine maps of z, box 1 by a stretch and box 2 by a shear plus a
stretch; the surface velocity of a point is known exactly (piecewise affine).
"""

from __future__ import annotations

from typing import NamedTuple

import torch


def rounded_box_sdf(u: torch.Tensor, half: torch.Tensor, radius: float) -> torch.Tensor:
    """SDF (...,) of a box with half extents ``half`` (3,) and edges rounded by ``radius``."""
    q = u.abs() - (half - radius)
    outside = q.clamp_min(0.0)
    outside = torch.sqrt((outside ** 2).sum(-1) + 1e-18)
    inside = q.max(-1).values.clamp_max(0.0)
    return outside + inside - radius


class TwoBoxFamily(NamedTuple):
    """Callables of the two-box family; q = 3 latent dimensions."""

    centers: torch.Tensor
    """(2, 3) box centres."""
    halves: torch.Tensor
    """(2, 3) half extents at z = 0."""
    radius: float

    @property
    def latent_size(self) -> int:
        return 3

    def maps(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A1(z), A2(z) (..., 3, 3): box 1 stretches in x by z0; box 2 shears (xy) by z1, stretches y by z2."""
        one = torch.ones_like(z[..., 0])
        zero = torch.zeros_like(z[..., 0])
        A1 = torch.stack([torch.stack([1 + z[..., 0], zero, zero], -1),
                          torch.stack([zero, one, zero], -1),
                          torch.stack([zero, zero, one], -1)], -2)
        A2 = torch.stack([torch.stack([one, z[..., 1], zero], -1),
                          torch.stack([zero, 1 + z[..., 2], zero], -1),
                          torch.stack([zero, zero, one], -1)], -2)
        return A1, A2

    def _local(self, x: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = z.expand(*x.shape[:-1], 3)
        A1, A2 = self.maps(z)
        c = self.centers.to(x)
        u1 = torch.linalg.solve(A1, (x - c[0])[..., None])[..., 0]
        u2 = torch.linalg.solve(A2, (x - c[1])[..., None])[..., 0]
        return u1, u2

    def sdf(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """g(x, z) (n,) for x (n, 3), z (3,) or (n, 3)."""
        u1, u2 = self._local(x, z)
        h = self.halves.to(x)
        return torch.minimum(rounded_box_sdf(u1, h[0], self.radius), rounded_box_sdf(u2, h[1], self.radius))

    def velocity(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """(n, 3, 3) exact dx/dz of the surface point x (the point u of its box is fixed)."""
        u1, u2 = self._local(x, z)
        h = self.halves.to(x)
        on_first = rounded_box_sdf(u1, h[0], self.radius) <= rounded_box_sdf(u2, h[1], self.radius)
        zeros = torch.zeros_like(u1[..., 0])
        v1 = torch.stack([torch.stack([u1[..., 0], zeros, zeros], -1)] + [torch.zeros_like(u1)] * 2, -1)
        v2 = torch.stack([torch.zeros_like(u2),
                          torch.stack([u2[..., 1], zeros, zeros], -1),
                          torch.stack([zeros, u2[..., 1], zeros], -1)], -1)
        return torch.where(on_first[:, None, None], v1, v2)


def two_box_family(radius: float = 0.06) -> TwoBoxFamily:
    """The two-box family used by the tests and ``bench/aaap.py``."""
    return TwoBoxFamily(
        centers=torch.tensor([[-0.42, 0.0, 0.0], [0.42, 0.0, 0.0]], dtype=torch.float64),
        halves=torch.tensor([[0.3, 0.22, 0.18], [0.25, 0.3, 0.2]], dtype=torch.float64),
        radius=radius,
    )
