"""Typed configuration: one dataclass per stage, presets ``tiny``/``cpu``/``paper``.

Configs are saved as plain JSON (``WS/config.json``) and loaded through
:func:`Config.from_dict`, which rejects unknown keys and wrong types with a
:class:`~genanalysis.errors.ConfigError` naming the key.
"""

from __future__ import annotations

import dataclasses
import json
import math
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
    near_fraction: float = 0.8
    """Fraction of samples near the surface; the rest is uniform in [-1, 1]^3 (DeepSDF, the paper
    preset: 47/50)."""
    noise_variances: tuple[float, float] = (0.001, 0.0001)
    """Variances of the Gaussian offsets of the near-surface samples (equal halves; DeepSDF, the
    paper preset: 0.005 and 0.0005). Offsets this tight put samples on thin parts (limbs,
    antennae, chair legs), the larger uniform share keeps the empty space free of spurious
    surface (bench/stage1_sampling.py)."""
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

    width: int = 128
    """Hidden units per layer of the MLP."""
    depth: int = 4
    """Hidden layers."""
    latent_size: int = 32
    """q: the dimension of a shape code z."""
    skip_layer: int | None = None
    """Layer whose input re-concatenates (x, z); None: the middle layer."""
    softplus_beta: float = 100.0
    """beta of the Softplus activations (sharpness)."""
    init_radius: float = 0.5
    """Geometric initialisation: g starts as the SDF of a sphere of this radius."""
    weight_norm: bool = True
    """Weight normalisation of the linear layers (DeepSDF)."""


@dataclass
class RegularizerConfig:
    """AAAP robust regulariser r(theta, z) in training (DESIGN §5.4)."""

    enabled: bool = True
    """False gives the 'NR' (no regulariser) ablation."""
    weight: float = 1e-4
    """lambda_d (with ``normalize="displacement"``; ~300x smaller than the paper's plain sum)."""
    every: int = 2
    """Apply every N training steps (2 keeps a regularised run within 2x the unregularised time,
    bench/aaap.py)."""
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
    """Neighbours of each sample in the AAAP energy (DESIGN §5.1)."""
    mu_r: float = 0.01
    """mu_r: weight of the rotation (skew) part of each local affine map."""
    mu_s: float = 0.01
    """mu_s: weight of the symmetric (stretch) part of each local affine map."""
    penalty: Literal["relative", "absolute"] = "relative"
    """mu_r, mu_s relative to the neighbourhood's scale, or absolute."""
    model: Literal["aaap", "acap"] = "aaap"
    """As-affine-as-possible, or as-conformal-as-possible (the paper's comparison)."""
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
    normalize: Literal["none", "displacement"] = "displacement"
    """"none": the paper's sum; "displacement": divide each direction's sum by
    sum_ij |d_i - d_j|^alpha (scale-free; does not reward codes that change nothing). The paper's
    sum at weight 1e-4 collapsed interpolated codes to one blob in bench/interpolation.py (800
    steps, chairs); the scale-free ratio at 1e-4 lowers the non-affine fraction as much as 1e-3
    (0.156 vs 0.159, NR 0.192) at a third of the Chamfer cost (bench/regularizer.py)."""


@dataclass
class TrainConfig:
    """Auto-decoder training (DESIGN §4.3)."""

    steps: int = 2500
    """Training steps (about 10 minutes on 16 chairs on a 2-core CPU, bench/train.py)."""
    shapes_per_batch: int = 8
    """Shapes whose SDF samples enter one step."""
    samples_per_shape: int = 2048
    """SDF samples drawn per shape per step."""
    lr_net: float = 1e-3
    """Adam learning rate of the decoder."""
    lr_latent: float = 5e-3
    """Adam learning rate of the codes."""
    lr_decay_every: int = 1000
    """Both learning rates are multiplied by lr_decay_factor every this many steps."""
    lr_decay_factor: float = 0.5
    """Step decay of the learning rates."""
    kl_weight: float = 1e-5
    """lambda_KL, weight of the latent prior term."""
    latent_prior: Literal["kl", "code"] = "kl"
    """"kl": KL(N(mu, diag var) of the batch's codes || N(0, I)); "code": DeepSDF's mean ||z||^2/2."""
    loss: Literal["l2", "clamped_l1"] = "clamped_l1"
    """Data term: DeepSDF's L1 of values clamped to [-clamp, clamp], or the squared error (the
    paper preset): the squared error lets the few far samples dominate and smooths thin parts away."""
    clamp: float = 0.1
    """DeepSDF's clamping distance of ``loss="clamped_l1"`` (normalised units)."""
    latent_init_std: float = 0.01
    """Codes start as N(0, latent_init_std^2)."""
    checkpoint_every: int = 250
    """Write checkpoints/step_<k>.pt (and last.pt) every this many steps."""
    log_every: int = 10
    """Progress-bar refresh interval (steps); logs/train.csv has every step."""
    seed: int = 0
    """Seed of the batch, sample and regulariser draws."""


@dataclass
class FitConfig:
    """Latent fitting with frozen weights (DESIGN §4.4)."""

    steps: int = 400
    """Adam steps per code."""
    lr: float = 5e-3
    """Adam learning rate of the code."""
    samples_per_step: int = 4096
    """SDF samples of the shape per step."""
    kl_weight: float = 1e-5
    """Weight of the code prior."""
    seed: int = 0
    """Seed of the sample draws (mixed with each shape id)."""


@dataclass
class TTOConfig:
    """Test-time optimisation (DESIGN §5.5)."""

    enabled: bool = True
    """False skips TTO (the "no TTO" ablation)."""
    steps: int = 1500
    """Adam steps on the decoder weights (the paper preset: 200). On COSEG chairs 200 / 600 / 1500
    steps of the test shapes alone gave their CD x1e3 6.7 / 5.3 / 3.4 (before TTO 9.5; README)."""
    lr: float = 2e-4
    """Adam learning rate of the decoder weights (the paper preset: 1e-4). After 1500 steps "all",
    CD x1e3 of all shapes at 1e-4 / 2e-4 / 3e-4: COSEG chairs 3.66 / 2.92 / 2.63, aliens
    4.53 / 4.36 / 5.55, vases 1.02 / 0.99 / 1.75 (3e-4 breaks up a few test shapes; README)."""
    schedule: Literal["constant", "cosine"] = "constant"
    """Learning rate over the steps: ``lr`` throughout, or ``lr`` annealed to 0 on a half cosine."""
    shapes: Literal["test", "all"] = "all"
    """Whose data term enters: the test shapes' alone (the paper's form, and the paper preset's), or
    the training shapes' too, as many per step ("all"): the one decoder Stages II-III read for every
    shape then keeps fitting the training shapes (COSEG chairs, training shapes' CD x1e3: 1.8
    before TTO; 3.1 / 9.9 / 24 after 200 / 600 / 1500 steps of the test shapes alone; 1.8 after
    1500 steps "all", whose test shapes get 4.8)."""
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
    """Grid points per axis on [-1, 1]^3 (normalised frame)."""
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

    num_points: int = 500
    """n: samples per shape on the reconstruction."""
    k: int = 10
    """Neighbours per sample (AAAP energy, kNN graph of Stages II and IV)."""
    num_fields: int = 16
    """l: tangent-space fields kept (smallest eigenvalues)."""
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

    num_steps: int = 10
    """K intermediate shapes (the paper's 5; the paper preset keeps it). 10 with 3 projection
    iterations and the starting points' energy costs what 5 with 8 and the predicted points' energy
    cost, and lowers the error on every built-in collection measured (README)."""
    neighbours: int = 5
    """Pairs: each shape's nearest neighbours in latent space (plus a spanning tree)."""
    projection_tol: float = 1e-4
    """Joint projection stops when max |g| falls below this."""
    projection_iterations: int = 3
    """Gauss-Newton iterations of each joint projection; the points still off the level set
    then take per-point Newton steps."""
    refresh_energy: bool = False
    """The joint projection's AAAP energy is that of the predicted points (True) or that of the
    step's starting points, already built for the displacement operator (False: one
    neighbourhood search and one assembly fewer per step)."""
    max_residual: float = 1e-2
    """A matched point with final |g| above this did not reach the target (weight 0)."""
    min_landed: float = 0.5
    """A pair where a smaller fraction of the points reaches the target is skipped."""
    min_weight: float = 1e-3
    """A pair whose mean weight is below this has no overlap (skipped)."""
    correspondence: Literal["paper", "round-trip", "consistent"] = "consistent"
    """How transfer, evaluation and the report read a match (Stage IV: ``segment.correspondence``;
    README, matching/consistency.py):
    "paper": Stage III's points and distortion weights as the paper makes them; "round-trip":
    where the match back exists, a source sample whose round trip source -> target -> source ends
    farther than ``round_trip_tol`` from it takes frame-nn's point (the nearest target sample in
    the common frame); "consistent": the same check (the closest target surface point instead),
    then the displacement field smoothed over the source and re-projected onto the target, and
    each point's confidence from its distance to the target in the common frame."""
    round_trip_tol: float = 0.1
    """"round-trip" / "consistent": largest round-trip miss kept (normalised frame)."""
    smoothing: Literal["affine", "median"] = "affine"
    """"consistent": each smoothing pass moves a sample by the least-squares affine displacement
    field of its ``smoothing_neighbours`` nearest source samples ("affine") or by their median
    displacement ("median", the earlier default, with 20 neighbours and 2 passes; README)."""
    smoothing_neighbours: int = 40
    """"consistent": source samples whose displacements move each sample."""
    smoothing_passes: int = 8
    """"consistent": smoothing passes (0: none)."""
    confidence_distance: float = 0.1
    """"consistent": distance from the source sample to the target surface (normalised frame) at
    which a correspondence's confidence is 0.5."""
    agreement_distance: float = 0.0
    """"consistent": distance between the read point and Stage III's own point (normalised frame) at
    which the confidence halves again (0: the frame distance alone)."""
    confidence_scale: Literal["absolute", "collection"] = "absolute"
    """"consistent": ``confidence_distance`` and ``agreement_distance`` are normalised-frame lengths
    ("absolute") or multiples of the medians of the two distances over Stage III's pairs of the
    collection ("collection": the confidence then adapts to how far apart the collection's shapes
    lie in the common frame; README)."""


@dataclass
class SegmentConfig:
    """Stage IV (DESIGN §8)."""

    num_oversegments: int = 60
    """m: over-segments per shape (the paper's 60)."""
    num_similar: int = 10
    """Most similar shapes (mean match weight) each shape is linked to in the block affinity."""
    cross_weight: float = 2.0
    """lambda: weight of the cross-shape blocks of the affinity."""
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
    num_parts_rule: Literal["eigengap", "typical-shape"] = "eigengap"
    """"njw", num_parts None: K at the largest spectral gap ("eigengap"), or that K lowered to the
    largest K whose clustering gives the median shape all K parts ("typical-shape", README)."""
    clustering: Literal["njw", "fps-gmm"] = "njw"
    """"njw": unit-length embedding rows, k-means, K by the eigengap; "fps-gmm": DESIGN §8.3 as written."""
    project_shapes: bool = True
    """Embed orthogonally to the per-shape constant functions (False: DESIGN §8.3's plain embedding)."""
    embedding_columns: int | None = None
    """"njw": spectral embedding columns the k-means sees; None: all (9)."""
    assignment: Literal["kmeans", "ward"] = "kmeans"
    """"njw": the unit embedding rows are cut into K clusters by k-means with 10 restarts
    ("kmeans") or by Ward's agglomeration ("ward", deterministic: it lifts the oracle rung on 6
    of 9 collections but not the product on every one, README)."""
    over_clustering: float = 1.0
    """"njw": k-means into round(over_clustering * K) clusters, then merged pairwise, most
    associated first (W(A, B) / sqrt(vol A vol B)), down to K; 1: plain k-means (README)."""
    input_mapping: Literal["surface", "centroid"] = "surface"
    """Sample labels -> input mesh faces: "surface" (samples vote on the face they lie on, the rest
    filled along the mesh, stopping at creases) or "centroid" (sample nearest each face centroid)."""
    correspondence: Literal["paper", "round-trip", "consistent"] = "paper"
    """How Stage IV reads the matches (``match.correspondence`` says how transfer and evaluation
    read them): Stage III's own by default, since the consistent reading leaves Stage IV's
    ladder within 1.2 points at the true K but lost 12 points at automatic K on built-in tables
    (README)."""
    input_smoothness: float = 3.0
    """"surface" mapping: weight of the graph cut that moves label boundaries onto the input
    mesh's concave creases (0: no graph cut)."""
    within_exponent: float = 1.0
    """p of the within-shape affinity exp(−(D_O / σ̄)^(2p) / 2) between the segments of one shape
    (1: the paper's Gaussian; 2: a sharper kernel, a switch: it raised Stage IV on four of nine
    workspaces and lowered it on the next build's COSEG vases, README)."""
    mirror_weight: float = 0.0
    """Weight of the within-shape links from each segment to its mirror image's segments, across the
    collection's planes of mirror symmetry among x, y, z = 0 of the normalised frame (0: none, the
    paper's affinity)."""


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
    frame_fallback: float = 2.0
    """Label and region transfer: a target input point or face farther than this many mean sample
    spacings from every analysis sample of the target (surface its reconstruction lost) takes the
    vote of the sources' input elements in the common frame (0: the carried samples decide
    everywhere; README)."""


@dataclass
class Config:
    """Everything a workspace was made with."""

    preset: Literal["tiny", "cpu", "paper"] = "cpu"
    """The preset this config started from (the defaults here are the cpu preset)."""
    device: str = "cpu"
    """torch device: cpu, cuda or cuda:<index>."""
    data: DataConfig = field(default_factory=DataConfig)
    """prepare: normalisation and SDF samples."""
    model: ModelConfig = field(default_factory=ModelConfig)
    """Stage I: the decoder."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """Stage I: auto-decoder training."""
    regularizer: RegularizerConfig = field(default_factory=RegularizerConfig)
    """Stage I: the AAAP regulariser (also the AAAP settings of Stage II)."""
    fit: FitConfig = field(default_factory=FitConfig)
    """Codes of shapes not trained on."""
    tto: TTOConfig = field(default_factory=TTOConfig)
    """Test-time optimisation."""
    reconstruct: ReconstructConfig = field(default_factory=ReconstructConfig)
    """Marching cubes."""
    analysis: AnalysisConfig = field(default_factory=AnalysisConfig)
    """Stage II."""
    match: MatchConfig = field(default_factory=MatchConfig)
    """Stage III."""
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    """Stage IV."""
    transfer: TransferConfig = field(default_factory=TransferConfig)
    """Label, keypoint and attribute transfer."""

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
        return _merge(base, _upgrade(data), source, "")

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


#: Numeric fields that may be 0 (every other number must be positive; seeds may be anything).
_MAY_BE_ZERO = {"data.test_count", "regularizer.start_step", "train.kl_weight", "fit.kl_weight", "tto.weight",
                "regularizer.weight", "regularizer.newton_steps", "analysis.fit_penalty", "match.num_steps",
                "match.min_landed", "match.min_weight", "segment.cross_weight", "segment.input_smoothness",
                "reconstruct.min_component_fraction", "data.max_ambiguous", "regularizer.mu_r", "regularizer.mu_s",
                "match.round_trip_tol", "match.smoothing_passes", "match.agreement_distance",
                "segment.mirror_weight", "transfer.frame_fallback"}
#: Fields that are fractions: at most 1.
_FRACTIONS = {"match.min_landed", "match.min_weight", "reconstruct.min_component_fraction", "data.max_ambiguous",
              "train.lr_decay_factor"}


def _upgrade(data: dict[str, Any]) -> dict[str, Any]:
    """A config written before ``match.correspondence``: ``round_trip_tol`` null meant "paper",
    a number meant "round-trip"."""
    match = data.get("match")
    if not isinstance(match, dict) or "correspondence" in match or "round_trip_tol" not in match:
        return data
    match = dict(match)
    if match["round_trip_tol"] is None:
        del match["round_trip_tol"]
        match["correspondence"] = "paper"
    else:
        match["correspondence"] = "round-trip"
    return data | {"match": match}


def _check_positive(cfg: Config) -> None:
    """Every number of every section in range (positive unless listed in _MAY_BE_ZERO, finite,
    fractions at most 1), then the checks one field alone does not say."""
    for section, kind in typing.get_type_hints(Config).items():
        if not dataclasses.is_dataclass(kind):
            continue
        sub = getattr(cfg, section)
        for name in typing.get_type_hints(kind):
            value, key = getattr(sub, name), f"{section}.{name}"
            if isinstance(value, bool) or not isinstance(value, (int, float)) or name == "seed":
                continue
            if not math.isfinite(value):
                raise ConfigError(f"{key!r} must be a finite number, got {value!r}")
            if value < 0 or (value == 0 and key not in _MAY_BE_ZERO):
                raise ConfigError(f"{key!r} must be {'>= 0' if key in _MAY_BE_ZERO else 'positive'}, got {value!r}")
            if key in _FRACTIONS and value > 1:
                raise ConfigError(f"{key!r} is a fraction and must be at most 1, got {value!r}")
    if not re.fullmatch(r"cpu|cuda(:\d+)?", str(cfg.device)):
        raise ConfigError(f"'device' must be cpu, cuda or cuda:<index>, got {cfg.device!r}")
    if cfg.regularizer.max_angle > 180:
        raise ConfigError(f"'regularizer.max_angle' is an angle in degrees, at most 180, got {cfg.regularizer.max_angle!r}")
    if cfg.segment.min_parts > cfg.segment.max_parts:
        raise ConfigError(f"'segment.min_parts' ({cfg.segment.min_parts}) exceeds 'segment.max_parts' "
                          f"({cfg.segment.max_parts})")
    if cfg.segment.embedding_columns is not None and cfg.segment.embedding_columns < 1:
        raise ConfigError(f"'segment.embedding_columns' must be >= 1 or null, got {cfg.segment.embedding_columns!r}")
    if cfg.segment.over_clustering < 1:
        raise ConfigError(f"'segment.over_clustering' must be >= 1 (1: plain k-means), got {cfg.segment.over_clustering!r}")
    if cfg.segment.min_parts < 2:
        raise ConfigError(f"'segment.min_parts' must be >= 2, got {cfg.segment.min_parts!r}")
    if cfg.model.depth < 2:
        raise ConfigError(f"'model.depth' must be at least 2, got {cfg.model.depth}")


def _tiny() -> Config:
    return Config(
        preset="tiny",
        data=DataConfig(num_samples=20_000, num_surface=4000),
        model=ModelConfig(width=32, depth=3, latent_size=16),
        train=TrainConfig(steps=60, shapes_per_batch=4, samples_per_shape=1024, lr_net=1e-3,
                          lr_latent=1e-2, lr_decay_every=50, checkpoint_every=20, log_every=5),
        regularizer=RegularizerConfig(num_points=100, num_directions=2, every=5, normalize="none"),
        fit=FitConfig(steps=40, lr=1e-2, samples_per_step=2048),
        tto=TTOConfig(steps=5),
        reconstruct=ReconstructConfig(resolution=32, chunk=16_384),
        analysis=AnalysisConfig(num_points=200, num_fields=8),
        match=MatchConfig(num_steps=1, neighbours=1),
        segment=SegmentConfig(num_oversegments=12, num_similar=3),
    )


def _cpu() -> Config:
    # the dataclass defaults: Stage I sized for a shared 2-core CPU, Stages II-IV so that
    # `run --data builtin:chair:12 --preset cpu` stays inside 10 min there. Stage III: on the
    # README run K = 2 / 5 / 10 (8 projection iterations) gave correspondence error 0.068 / 0.051 /
    # 0.039 (frame-nn 0.039) at 55 / 88 / 158 s for 76 pairs; K = 10 with 3 iterations and the
    # starting points' energy takes the time of K = 5 (README)
    return Config(preset="cpu")


def _paper() -> Config:
    return Config(
        preset="paper",
        data=DataConfig(near_fraction=47 / 50, noise_variances=(0.005, 0.0005)),
        model=ModelConfig(width=512, depth=8, latent_size=256, skip_layer=4),
        train=TrainConfig(steps=200_000, shapes_per_batch=64, samples_per_shape=16_384, loss="l2",
                          lr_net=1e-4, lr_latent=1e-3, lr_decay_every=50_000, checkpoint_every=5000),
        regularizer=RegularizerConfig(num_points=2000, num_directions=8, mu_r=1.0, mu_s=1.0, every=1,
                                      normalize="none"),
        fit=FitConfig(steps=800, samples_per_step=8192),
        tto=TTOConfig(steps=200, lr=1e-4, shapes="test"),
        reconstruct=ReconstructConfig(resolution=256),
        analysis=AnalysisConfig(num_points=2000, num_fields=20),
        match=MatchConfig(num_steps=5, neighbours=10, projection_iterations=8, refresh_energy=True),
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
