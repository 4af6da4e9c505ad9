"""Typed config of the `poses` stage (params.yaml section `poses`). Defaults are the `default` profile."""

from __future__ import annotations

from dataclasses import dataclass, field

MATCHERS = ("auto", "exhaustive", "sequential")
CAMERA_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV")
CAMERA_MODES = ("auto", "single", "per_image")
INTRINSICS_PRIORS = ("none", "focal", "fixed")


@dataclass
class SiftConfig:
    """SIFT extraction and matching (pycolmap SiftExtractionOptions / SiftMatchingOptions)."""

    max_image_size: int = 1600          # extraction downsizes larger images (keypoints are rescaled back)
    max_num_features: int = 8192
    first_octave: int = -1              # -1 upsamples once, finding small-scale features
    peak_threshold: float = 0.0066667   # DoG contrast threshold (COLMAP's 0.02 / octave_resolution)
    # Scenes whose images are larger than large_image_size (long side, as extracted) use these two
    # instead: upsampling 1600 px images quadruples the pixels for features the full size already
    # has; a lower threshold recovers their number. On fountain-P11 at 1600 px: 3x less SfM time,
    # AUC@5 0.982 vs 0.981 (benchmarks/bench_poses.py).
    large_image_size: int = 1000
    large_first_octave: int = 0
    large_peak_threshold: float = 0.004
    estimate_affine_shape: bool = False
    domain_size_pooling: bool = False
    dsp_num_scales: int = 10            # scales a DSP descriptor pools over (COLMAP's default 10)
    max_ratio: float = 0.8              # Lowe ratio test
    max_distance: float = 0.7
    cross_check: bool = True
    guided_matching: bool = False       # re-match under the verified epipolar geometry

    def __post_init__(self) -> None:
        if self.max_num_features < 100:
            raise ValueError(f"sift.max_num_features={self.max_num_features}: use at least 100")
        if not 0.0 < self.max_ratio <= 1.0:
            raise ValueError(f"sift.max_ratio={self.max_ratio}: must be in (0, 1]")


@dataclass
class PosesConfig:
    """pycolmap SfM per scene, and how a run is judged.

    matcher: "exhaustive" matches all pairs, "sequential" matches each image with its
    `sequential_overlap` successors (for ordered captures; no vocabulary tree needed), "auto" is
    exhaustive up to `exhaustive_max_images` images and sequential above.
    intrinsics_prior: "none" lets SfM estimate the focal length from a default guess; "focal"
    starts from the scene's known intrinsics (ground-truth K, else scene.json extra["focal_px"])
    and refines them; "fixed" (default) keeps ground-truth K constant with a PINHOLE model (for
    calibrated, undistorted captures; an EXIF focal is only ever a refined starting value). On
    fountain-P11 / Herz-Jesus-P8 at 1600 px "fixed" lifts AUC@5 from 0.93 / 0.94 to 0.99 / 0.99
    (benchmarks/bench_poses.py). Scenes without known intrinsics always run as "none".
    A user calibration of an `images` source (scene.json extra["calibration"]) counts as exact.
    final_ba: self-calibrated models (intrinsics not held fixed) get a final global bundle adjustment of
    the shared intrinsics, the principal point included (`sfm.refine_intrinsics`).
    uncalibrated: scenes with ground-truth cameras are run a second time without seeing GT K (EXIF focal
    priors only); its scores are the metrics' "uncalibrated" entry.
    rescue: a scene that leaves views unregistered is run again with `rescue_peak_threshold` (4.4x lower DoG
    threshold: dark, low-contrast images get features; guided matching under the verified geometry), with
    affine-shape + domain-size-pooled SIFT (`rescue_affine_dsp`) on copies blurred by `rescue_denoise_sigma`
    px (noise at a low threshold otherwise becomes features); the pass registering more views after the pose
    gate is kept (the first on a tie). On the darkened real templeSparseRing: 13/16, AUC@20 0.58 -> 16/16, 0.93.
    gate_max_epipolar_px: the pose gate (`sfm.pose_gate`): a registered view is dropped when its verified
    pairs' inlier matches lie, by inlier count, mostly further than this (median) from the epipolar lines of
    the estimated poses.
    min_registered_ratio: registered / total views per scene with ground-truth cameras, below which the
    scene is "failed" (reason with the count; partial poses in `<scene>/partial/`, never read downstream).
    failed_scene_policy: "continue" goes on with the other scenes unless all failed; "fail" makes any failed
    scene fail the stage (`check_registration`).
    """

    matcher: str = "auto"
    exhaustive_max_images: int = 60
    sequential_overlap: int = 10
    camera_model: str = "SIMPLE_RADIAL"
    camera_mode: str = "single"
    intrinsics_prior: str = "fixed"
    min_registered_ratio: float = 0.5
    min_images: int = 3
    min_num_inliers: int = 15           # two-view geometry: verified pairs need this many inliers
    init_min_num_inliers: int = 100     # initial pair of the incremental mapper
    abs_pose_min_num_inliers: int = 15  # registering a further image (COLMAP default 30)
    ba_refine_principal_point: bool = False
    ba_global_max_refinements: int = 5
    final_ba: bool = True                      # self-calibrated models: a last global BA of the shared intrinsics
    final_ba_refine_principal_point: bool = True
    final_ba_max_pp_shift: float = 0.05        # undo a final BA moving the principal point further (x image size)
    uncalibrated: bool = True                  # scenes with GT cameras: also score a run that does not see GT K
    rescue: bool = True                        # scenes leaving views unregistered get a second, low-texture pass
    rescue_peak_threshold: float = 0.0015      # the rescue pass's sift.peak_threshold
    rescue_guided_matching: bool = True        # and its sift.guided_matching (other sift options as configured)
    rescue_affine_dsp: bool = True             # and affine-shape + domain-size-pooled SIFT
    rescue_dsp_num_scales: int = 5             # DSP over 5 scales: dark temple AUC@5/20 0.725/0.931 (10: 0.734/0.933), extraction 0.6-0.9x
    rescue_denoise_sigma: float = 0.8          # and a Gaussian blur (px) of the images before extraction, 0 = none
    gate_max_epipolar_px: float = 2.0          # pose gate: verified pairs must agree with the poses to this (0 = off)
    failed_scene_policy: str = "continue"      # a failed GT scene: "continue" (marked failed) or "fail" the stage
    num_threads: int = -1               # -1 = all cores
    seed: int = 0
    colmap_log_level: int = 1           # COLMAP's own log on stderr: 0 info, 1 warnings, 2 errors only
    max_runtime_s: int = -1             # per scene mapping time limit in seconds, -1 = none
    sift: SiftConfig = field(default_factory=SiftConfig)

    def __post_init__(self) -> None:
        for name, value, valid in (("matcher", self.matcher, MATCHERS), ("camera_model", self.camera_model, CAMERA_MODELS),
                                   ("camera_mode", self.camera_mode, CAMERA_MODES),
                                   ("intrinsics_prior", self.intrinsics_prior, INTRINSICS_PRIORS)):
            if value not in valid:
                raise ValueError(f"poses.{name}={value!r} is not one of {list(valid)}")
        if self.failed_scene_policy not in ("continue", "fail"):
            raise ValueError(f"poses.failed_scene_policy={self.failed_scene_policy!r} is not one of ['continue', 'fail']")
        if not 0.0 <= self.min_registered_ratio <= 1.0:
            raise ValueError(f"poses.min_registered_ratio={self.min_registered_ratio}: must be in [0, 1]")
        if self.min_images < 2:
            raise ValueError(f"poses.min_images={self.min_images}: SfM needs at least 2 images")
