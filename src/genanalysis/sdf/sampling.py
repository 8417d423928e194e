"""DeepSDF's layout of SDF samples (DESIGN §4.1): near-surface plus uniform.

Of ``num_samples`` samples, ``round(num_samples * near_fraction)`` lie near the
surface (surface points plus isotropic Gaussian offsets; the first half with the
first variance, the second half with the second) and the rest are uniform in the
cube [-1, 1]^3. The samples are stored in that order.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from genanalysis.errors import InputError


class SdfSamples(NamedTuple):
    """SDF samples of one shape, in the normalised frame.

    Attributes
    ----------
    points : (N, 3) float32
        Query points: near-surface (first half, second half) then uniform.
    sdf : (N,) float32
        Signed distance, negative inside.
    surface_points : (S, 3) float32
        Points on the surface (area-weighted for meshes).
    surface_normals : (S, 3) float32
        Unit outward normals at ``surface_points``.
    """

    points: np.ndarray
    sdf: np.ndarray
    surface_points: np.ndarray
    surface_normals: np.ndarray


class SampleCounts(NamedTuple):
    """How ``num_samples`` splits: ``near_wide + near_narrow + uniform``."""

    near_wide: int
    near_narrow: int
    uniform: int


def sample_counts(num_samples: int, near_fraction: float) -> SampleCounts:
    """Split ``num_samples`` into the two near-surface halves and the uniform part."""
    if int(num_samples) != num_samples or num_samples <= 0:
        raise InputError(f"num_samples must be a positive integer, got {num_samples}")
    if not 0.0 <= near_fraction <= 1.0:
        raise InputError(f"near_fraction must lie in [0, 1], got {near_fraction}")
    near = int(round(num_samples * near_fraction))
    wide = near // 2
    return SampleCounts(wide, near - wide, int(num_samples) - near)


def query_points(surface: np.ndarray, num_samples: int, near_fraction: float,
                 variances: tuple[float, float], rng: np.random.Generator) -> np.ndarray:
    """Query points of DeepSDF's scheme around given surface points.

    Parameters
    ----------
    surface : (m, 3) float array
        Surface points to perturb, with ``m >= ceil(near / 2)`` where ``near`` is the
        number of near-surface samples; point ``i`` is perturbed once with each
        variance (the wide half uses the first ``near_wide`` of them).
    num_samples : int
    near_fraction : float
    variances : (float, float)
        Variances (not standard deviations) of the per-coordinate Gaussian offsets,
        normalised units squared.
    rng : numpy.random.Generator

    Returns
    -------
    (num_samples, 3) float64
        Near (wide), near (narrow), then uniform in [-1, 1]^3.
    """
    counts = sample_counts(num_samples, near_fraction)
    surface = np.asarray(surface, dtype=np.float64)
    if len(surface) < counts.near_narrow:
        raise InputError(f"need {counts.near_narrow} surface points, got {len(surface)}")
    if min(variances) < 0:
        raise InputError(f"noise variances must be non-negative, got {variances}")
    std_wide, std_narrow = (float(np.sqrt(v)) for v in variances)
    wide = surface[:counts.near_wide] + rng.normal(0.0, std_wide, (counts.near_wide, 3))
    narrow = surface[:counts.near_narrow] + rng.normal(0.0, std_narrow, (counts.near_narrow, 3))
    uniform = rng.uniform(-1.0, 1.0, (counts.uniform, 3))
    return np.concatenate([wide, narrow, uniform])


def near_surface_count(num_samples: int, near_fraction: float) -> int:
    """Surface points :func:`query_points` needs (the larger near half)."""
    return sample_counts(num_samples, near_fraction).near_narrow
