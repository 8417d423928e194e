"""Typed configuration: one dataclass per stage, presets ``tiny``/``cpu``/``paper``.

Configs are saved as plain JSON (``WS/config.json``) and loaded through
:func:`Config.from_dict`, which rejects unknown keys and wrong types with a
:class:`~genanalysis.errors.ConfigError` naming the key.
"""

from __future__ import annotations

import dataclasses
import json
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from genanalysis.errors import ConfigError


@dataclass
class DataConfig:
    """SDF sampling (DESIGN §4.1)."""

    num_samples: int = 250_000
    """SDF samples per shape (near-surface + uniform)."""
    near_fraction: float = 47 / 50
    """Fraction of samples near the surface; the rest is uniform in [-1, 1]^3."""
    noise_variances: tuple[float, float] = (0.005, 0.0005)
    """Variances of the Gaussian offsets of the near-surface samples (equal halves)."""
    num_surface: int = 30_000
    """Surface points (with normals) stored per shape."""
    margin: float = 1.03
    """Bounding-sphere radius after normalisation is 1/margin."""
    pointcloud_k: int = 8
    """Nearest points whose normals vote for the sign, for oriented point clouds."""
    repair: bool = True
    """Repair non-watertight meshes (else refuse them)."""
    max_ambiguous: float = 0.01
    """Largest fraction of probe points with an indecisive winding number (|w| in (1/4, 3/4))
    accepted for a mesh that is still open after repair."""
    normal_k: int = 10
    """Nearest points for PCA normals of point clouds without normals."""
    test_count: int = 0
    """Shapes (last in id order) put in the "test" split when the source has no official split."""
    seed: int = 0
    """Seed of the per-shape sampling RNG (mixed with each shape id)."""


@dataclass
class ModelConfig:
    """Decoder g(x, z) (DESIGN §4.2)."""

    width: int = 192
    depth: int = 5
    latent_size: int = 64
    skip_layer: int | None = None
    """Layer whose input re-concatenates (x, z); None: the middle layer."""
    softplus_beta: float = 100.0
    init_radius: float = 0.5
    """Geometric initialisation: g starts as the SDF of a sphere of this radius."""
    weight_norm: bool = True


@dataclass
class RegularizerConfig:
    """AAAP robust regulariser r(theta, z) in training (DESIGN §5.4)."""

    enabled: bool = True
    """False gives the 'NR' (no regulariser) ablation."""
    weight: float = 1e-4
    """lambda_d."""
    every: int = 1
    """Apply every N training steps."""
    start_step: int = 0
    """First step at which the regulariser is applied."""
    num_latents: int = 1
    """Latents per application."""
    latent_source: Literal["normal", "empirical", "interpolation"] = "interpolation"
    """z ~ N(0, I) (paper), z ~ N(mean, diag var) of the current codes, or on segments
    between two training codes (default: codes start at N(0, 0.01^2), so N(0, I) codes
    are far outside the trained shapes, where seeds fail to project and r is 0)."""
    num_points: int = 500
    """Surface samples per latent."""
    num_directions: int = 4
    """Directions v in the unit ball per latent."""
    k: int = 10
    mu_r: float = 0.01
    mu_s: float = 0.01
    penalty: Literal["relative", "absolute"] = "relative"
    model: Literal["aaap", "acap"] = "aaap"
    alpha: float = 1.0
    """Exponent of the robust residual |A_i (p_i - p_j) - (d_i - d_j)|^alpha."""
    max_angle: float = 60.0
    """Neighbours whose normals differ by more than this (degrees) are dropped."""
    subsample: Literal["random", "fps"] = "random"
    """How num_points seeds are drawn from the nearest training shape's surface samples."""
    newton_steps: int = 3
    """Newton projection steps of the seeds onto g(., z) = 0."""
    newton_max_step: float = 0.1
    """Longest Newton step (normalised units)."""
    projection_tol: float = 0.01
    """Projected seeds with |g| above this are discarded."""
    normalize: Literal["none", "displacement"] = "none"
    """"none": the paper's sum; "displacement": divide each direction's sum by
    sum_ij |d_i - d_j|^alpha (scale-free; does not reward codes that change nothing)."""


@dataclass
class TrainConfig:
    """Auto-decoder training (DESIGN §4.3)."""

    steps: int = 3000
    shapes_per_batch: int = 16
    samples_per_shape: int = 4096
    """SDF samples drawn per shape per step."""
    lr_net: float = 5e-4
    lr_latent: float = 1e-3
    lr_decay_every: int = 1000
    lr_decay_factor: float = 0.5
    kl_weight: float = 1e-5
    """lambda_KL, weight of the latent prior term."""
    latent_prior: Literal["kl", "code"] = "kl"
    """"kl": KL(N(mu, diag var) of the batch's codes || N(0, I)); "code": DeepSDF's mean ||z||^2/2."""
    loss: Literal["l2", "clamped_l1"] = "l2"
    """Data term: squared error, or DeepSDF's L1 of values clamped to [-clamp, clamp]."""
    clamp: float = 0.1
    latent_init_std: float = 0.01
    """Codes start as N(0, latent_init_std^2)."""
    checkpoint_every: int = 500
    log_every: int = 10
    seed: int = 0


@dataclass
class FitConfig:
    """Latent fitting with frozen weights (DESIGN §4.4)."""

    steps: int = 400
    lr: float = 5e-3
    samples_per_step: int = 8192
    kl_weight: float = 1e-5
    seed: int = 0


@dataclass
class TTOConfig:
    """Test-time optimisation (DESIGN §5.5)."""

    enabled: bool = True
    steps: int = 200
    lr: float = 1e-4
    weight: float = 0.1
    """mu: weight of the regulariser around each test code."""
    weighting: bool = True
    """False: w = 1 in the ball (the 'no weighting' ablation)."""
    latents_per_step: int = 1
    """Codes z drawn in the balls B(z_S0, c1) per step (Monte-Carlo of the integral)."""
    shapes_per_step: int = 8
    """Test shapes whose data term enters one step."""
    seed: int = 0
    """Seed of the shape, sample, code and direction draws."""


@dataclass
class ReconstructConfig:
    """Marching cubes reconstruction (DESIGN §4.4)."""

    resolution: int = 128
    chunk: int = 65_536
    """Grid points evaluated per decoder call."""
    coarse_to_fine: bool = True
    """Evaluate a 4x coarser grid first, then full resolution only near the surface."""
    largest_component: bool = False
    """Keep only the largest connected component (off: man-made shapes' thin parts may detach)."""
    min_component_fraction: float = 0.01
    """Drop components with fewer faces than this fraction of all faces (floaters)."""


@dataclass
class AnalysisConfig:
    """Stage II (DESIGN §6)."""

    num_points: int = 2000
    k: int = 10
    num_fields: int = 20
    generalized: bool = True
    """Solve H v = lambda M^T M v instead of H v = lambda v (bench/stages.py generalized: on
    12 procedural chairs the D across/within-part ratio is 2.07 vs 1.96 and the auto-K
    co-seg mIoU 0.53 vs 0.43)."""
    fit_penalty: float = 1e-3
    """Penalty on the symmetric traceless part of the local affine fits (0: plain least squares)."""
    max_components: int = 8
    """Shapes whose reconstruction (or sampled level set) has more connected components are
    skipped with a message. Learned chairs often detach thin legs (2-6 components seen on
    12 procedural chairs), so the default tolerates a few; 1 demands a single piece."""


@dataclass
class MatchConfig:
    """Stage III (DESIGN §7)."""

    num_steps: int = 5
    """K intermediate shapes."""
    neighbours: int = 10
    """Pairs: each shape's nearest neighbours in latent space."""
    projection_tol: float = 1e-4
    """Joint projection stops when max |g| falls below this."""
    max_residual: float = 1e-2
    """A matched point with final |g| above this did not reach the target (weight 0)."""
    min_landed: float = 0.5
    """A pair where a smaller fraction of the points reaches the target is skipped."""
    min_weight: float = 1e-3
    """A pair whose mean weight is below this has no overlap (skipped)."""
    round_trip_tol: float | None = None
    """None: Stage III's correspondences as the paper makes them. A distance (normalised frame, e.g.
    0.1): where the match back (target -> source) exists, a source sample whose round trip lands
    farther than this from where it started takes the nearest target sample in the common frame
    (frame-nn) instead; used by Stage IV, transfer and procedural-gt (README)."""


@dataclass
class SegmentConfig:
    """Stage IV (DESIGN §8)."""

    num_oversegments: int = 60
    num_similar: int = 10
    cross_weight: float = 2.0
    num_parts: int | None = None
    """None: chosen automatically."""
    tangent_cue: bool = True
    """False: the No-TanAnal ablation."""
    max_parts: int = 10
    """Largest number of parts considered when num_parts is None."""
    min_parts: int = 3
    """Smallest number of parts considered when num_parts is None. The largest spectral gap of every
    collection measured (README) is the one after K = 2, a split of a shape's top from its bottom; 3
    keeps that split from being taken as the part count (2: the eigengap over every K; max_parts wins
    when smaller)."""
    clustering: str = "njw"
    """"njw": unit-length embedding rows, k-means, K by the eigengap; "fps-gmm": DESIGN §8.3 as written."""
    project_shapes: bool = True
    """Embed orthogonally to the per-shape constant functions (False: DESIGN §8.3's plain embedding)."""
    embedding_columns: int | None = None
    """"njw": spectral embedding columns the k-means sees; None: all (9)."""
    input_mapping: str = "surface"
    """Sample labels -> input mesh faces: "surface" (samples vote on the face they lie on, the rest
    filled along the mesh, stopping at creases) or "centroid" (sample nearest each face centroid)."""
    input_smoothness: float = 3.0
    """"surface" mapping: weight of the graph cut that moves label boundaries onto the input
    mesh's concave creases (0: no graph cut)."""


@dataclass
class TransferConfig:
    """Transfer commands and the label / keypoint / region transfer protocols (DESIGN §9)."""

    sources: str | None = None
    """Comma-separated source ids of ``label-transfer-pdc`` / ``pck-keypointnet`` (None: chosen per category)."""
    num_sources: int = 5
    """Sources per category when they are chosen (the protocol: 5), fewer when the category is small."""
    k: int = 10
    """Carried source points voting for each target point (PDC: 10)."""
    tau: float = 3.0
    """Softmax temperature of the votes, softmax(-tau d), d in the normalised frame (PDC: 3)."""
    run_missing: bool = True
    """Run Stage III for (source, target) pairs without a match file; False: such a pair is an error."""


@dataclass
class Config:
    """Everything a workspace was made with."""

    preset: str = "cpu"
    device: str = "cpu"
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    regularizer: RegularizerConfig = field(default_factory=RegularizerConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    tto: TTOConfig = field(default_factory=TTOConfig)
    reconstruct: ReconstructConfig = field(default_factory=ReconstructConfig)
    analysis: AnalysisConfig = field(default_factory=AnalysisConfig)
    match: MatchConfig = field(default_factory=MatchConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    transfer: TransferConfig = field(default_factory=TransferConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> "Config":
        """Build a config from a (possibly partial) dict, starting from its preset.

        Keys absent from ``data`` keep the preset's values. Raises ConfigError on an
        unknown key or a value of the wrong type.
        """
        if not isinstance(data, dict):
            raise ConfigError("a config must be a JSON object", source)
        name = data.get("preset", "cpu")
        base = preset(name) if name in PRESETS else None
        if base is None:
            raise ConfigError(f"unknown preset {name!r} (choose from {', '.join(PRESETS)})", source)
        return _merge(base, data, source, "")

    def validate(self) -> "Config":
        _check_positive(self)
        return self


def _merge(obj: Any, data: dict[str, Any], source: str, prefix: str) -> Any:
    hints = typing.get_type_hints(type(obj))
    names = {f.name for f in dataclasses.fields(obj)}
    changes: dict[str, Any] = {}
    for key, value in data.items():
        where = f"{prefix}{key}"
        if key not in names:
            raise ConfigError(f"unknown key {where!r}", source)
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"{where!r} must be an object", source)
            changes[key] = _merge(current, value, source, where + ".")
        else:
            changes[key] = _coerce(value, hints[key], source, where)
    return dataclasses.replace(obj, **changes)


def _coerce(value: Any, hint: Any, source: str, where: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(value, inner[0], source, where)
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{where!r} must be one of {list(args)}, got {value!r}", source)
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(f"{where!r} must be a list of {len(args)} values", source)
        return tuple(_coerce(v, a, source, where) for v, a in zip(value, args))
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where!r} must be true or false, got {value!r}", source)
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where!r} must be an integer, got {value!r}", source)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where!r} must be a number, got {value!r}", source)
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where!r} must be a string, got {value!r}", source)
        return value
    return value


def _check_positive(cfg: Config) -> None:
    checks = {
        "data.num_samples": cfg.data.num_samples,
        "model.width": cfg.model.width,
        "model.depth": cfg.model.depth,
        "model.latent_size": cfg.model.latent_size,
        "train.steps": cfg.train.steps,
        "train.shapes_per_batch": cfg.train.shapes_per_batch,
        "train.samples_per_shape": cfg.train.samples_per_shape,
        "reconstruct.resolution": cfg.reconstruct.resolution,
        "analysis.num_points": cfg.analysis.num_points,
        "segment.num_oversegments": cfg.segment.num_oversegments,
        "segment.max_parts": cfg.segment.max_parts,
    }
    for key, value in checks.items():
        if value <= 0:
            raise ConfigError(f"{key!r} must be positive, got {value!r}")
    if not re.fullmatch(r"cpu|cuda(:\d+)?", str(cfg.device)):
        raise ConfigError(f"'device' must be cpu, cuda or cuda:<index>, got {cfg.device!r}")
    if cfg.match.round_trip_tol is not None and not cfg.match.round_trip_tol >= 0:
        raise ConfigError(f"'match.round_trip_tol' must be >= 0 or null, got {cfg.match.round_trip_tol!r}")
    if cfg.match.num_steps < 0:
        raise ConfigError(f"'match.num_steps' must be >= 0, got {cfg.match.num_steps!r}")
    if cfg.segment.embedding_columns is not None and cfg.segment.embedding_columns < 1:
        raise ConfigError(f"'segment.embedding_columns' must be >= 1 or null, got {cfg.segment.embedding_columns!r}")
    if cfg.segment.min_parts < 2:
        raise ConfigError(f"'segment.min_parts' must be >= 2, got {cfg.segment.min_parts!r}")
    if not cfg.segment.input_smoothness >= 0:
        raise ConfigError(f"'segment.input_smoothness' must be >= 0, got {cfg.segment.input_smoothness!r}")
    if cfg.segment.input_mapping not in ("surface", "centroid"):
        raise ConfigError(f"'segment.input_mapping' must be 'surface' or 'centroid', got {cfg.segment.input_mapping!r}")
    if cfg.model.depth < 2:
        raise ConfigError(f"'model.depth' must be at least 2, got {cfg.model.depth}")


def _tiny() -> Config:
    return Config(
        preset="tiny",
        data=DataConfig(num_samples=20_000, num_surface=4000),
        model=ModelConfig(width=32, depth=3, latent_size=16),
        train=TrainConfig(steps=60, shapes_per_batch=4, samples_per_shape=1024, lr_net=1e-3,
                          lr_latent=1e-2, lr_decay_every=50, checkpoint_every=20, log_every=5),
        regularizer=RegularizerConfig(num_points=100, num_directions=2, every=5),
        fit=FitConfig(steps=40, lr=1e-2, samples_per_step=2048),
        tto=TTOConfig(steps=5),
        reconstruct=ReconstructConfig(resolution=32, chunk=16_384),
        analysis=AnalysisConfig(num_points=200, num_fields=8),
        match=MatchConfig(num_steps=1, neighbours=1),
        segment=SegmentConfig(num_oversegments=12, num_similar=3),
    )


def _cpu() -> Config:
    # Stage I sized for a shared 2-core CPU: ~10 min on 16 chairs (bench/train.py chairs)
    return Config(
        preset="cpu",
        model=ModelConfig(width=128, depth=4, latent_size=32),
        train=TrainConfig(steps=2500, shapes_per_batch=8, samples_per_shape=2048, lr_net=1e-3, lr_latent=5e-3,
                          lr_decay_every=1000, checkpoint_every=250),
        fit=FitConfig(steps=400, lr=5e-3, samples_per_step=4096),
        # every 2nd step keeps a regularised run within 2x the unregularised time (bench/aaap.py); the paper's
        # unnormalised sum at weight 1e-4 collapsed interpolated codes to one blob in bench/interpolation.py
        # (800 steps, chairs), the scale-free ratio did not. On 12 chairs x 2500 steps the scale-free ratio at
        # 1e-4 lowers the non-affine fraction as much as 1e-3 (0.156 vs 0.159, NR 0.192) at a third of the
        # Chamfer cost (6.6e-3 vs 17.8e-3, NR 2.9e-3) and with lower correspondence error (bench/regularizer.py)
        regularizer=RegularizerConfig(every=2, normalize="displacement", weight=1e-4),
        # Stages II-IV sized so that `run --data builtin:chair:12 --preset cpu` stays inside 10 min on a
        # 2-core CPU. Stage III takes the paper's K = 5 intermediate shapes: on the README run K = 2 / 5 / 10
        # gave correspondence error 0.068 / 0.051 / 0.039 (frame-nn 0.039) at 55 / 88 / 158 s for 76 pairs
        analysis=AnalysisConfig(num_points=500, num_fields=16),
        match=MatchConfig(num_steps=5, neighbours=5),
    )


def _paper() -> Config:
    return Config(
        preset="paper",
        data=DataConfig(),
        model=ModelConfig(width=512, depth=8, latent_size=256, skip_layer=4),
        train=TrainConfig(steps=200_000, shapes_per_batch=64, samples_per_shape=16_384,
                          lr_net=1e-4, lr_latent=1e-3, lr_decay_every=50_000, checkpoint_every=5000),
        regularizer=RegularizerConfig(num_points=2000, num_directions=8, mu_r=1.0, mu_s=1.0),
        fit=FitConfig(steps=800),
        reconstruct=ReconstructConfig(resolution=256),
    )


PRESETS = {"tiny": _tiny, "cpu": _cpu, "paper": _paper}


def preset(name: str) -> Config:
    """A fresh copy of the named preset."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r} (choose from {', '.join(PRESETS)})")
    return PRESETS[name]()


def load_config(path: str | Path) -> Config:
    """Read a JSON config file (a partial one is completed from its preset)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError("config file not found", path) from None
    except json.JSONDecodeError as err:
        raise ConfigError(f"not valid JSON ({err.msg} at line {err.lineno})", path) from None
    return Config.from_dict(data, str(path)).validate()


def apply_overrides(cfg: Config, items: list[str] | None) -> Config:
    """``["segment.tangent_cue=false", "analysis.num_points=500"]`` applied to ``cfg`` (validated).

    Values are read as JSON (``false``, ``3``, ``0.5``, ``null``, ``"text"``), else taken as strings.
    Raises ConfigError for a malformed item or an unknown key.
    """
    if not items:
        return cfg
    data = cfg.to_dict()
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        try:
            value: Any = json.loads(text)
        except json.JSONDecodeError:
            value = text
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                raise ConfigError(f"--set {item}: unknown section {part!r}")
            node = node[part]
        if parts[-1] not in node:
            raise ConfigError(f"--set {item}: unknown key {key!r}")
        node[parts[-1]] = value
    return Config.from_dict(data, "--set").validate()
